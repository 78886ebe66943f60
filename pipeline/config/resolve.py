"""Reading options into the tree of :mod:`pipeline.config.options`: keys, values, presets, help.

:func:`make_config` is an algorithm's preset with ``key=value`` overrides, every key resolved
(:func:`resolve`: ``group.leaf``, a bare leaf, or a group name for its ``count``), every value
parsed to its leaf's type and the whole config checked (:mod:`pipeline.config.validate`);
:func:`reopen_config` reads a saved ``config.json`` back with the overrides a resume or an
evaluation may make; :func:`help_text` is ``--help``'s listing with an algorithm's defaults.
"""

from __future__ import annotations

import dataclasses
import sys
import typing

from pipeline.config.algorithms import ALGORITHMS, MAZE_IMITATION, RANDOM_TEXTURES, algorithm
from pipeline.config.errors import ConfigError
from pipeline.config.options import GROUPS, Config, options
from pipeline.config.reopening import ABSENT_MEANS, RESUMABLE
from pipeline.config.renamed import RENAMED, RENAMED_UNTIL

#: The old names a notice was printed for in this process (each is noted once).
_NOTED: set[str] = set()


def note_renamed(old: str, new: str, kind: str = "option") -> None:
    """One line on stderr, once per process for each ``old``: its new name and when it goes."""
    if old not in _NOTED:
        _NOTED.add(old)
        print(f"note: {kind} {old} is now {new}; the old name goes in {RENAMED_UNTIL}",
              file=sys.stderr)


def _renamed(key: str, known: dict) -> str:
    """The new key of an old spelling in :data:`RENAMED` (``group.leaf`` or, where no leaf has
    that name now, its bare leaf), with its notice; any other ``key`` unchanged."""
    if key in known:
        return key
    leaves = {k.split(".")[-1] for k in known}
    new = RENAMED.get(key) or next((n for o, n in RENAMED.items() if o.split(".")[-1] == key
                                    and key not in leaves), None)
    if new is None:
        return key
    note_renamed(key, new)
    return new


def resolve(key: str, algo: str) -> str:
    """The full key of ``key`` for ``algo``: a bare leaf or a group name is looked up; an old
    spelling (:data:`RENAMED`) is its new key, with a notice."""
    import difflib

    known = options()
    key = _renamed(key, known)
    if key in GROUPS and f"{key}.count" in known:
        key = f"{key}.count"
    if key not in known:
        matches = [k for k in known if k.split(".")[-1] == key]
        if len(matches) > 1:  # the one that applies to this algorithm, if only one does
            matches = [k for k in matches if algo in known[k][2]] or matches
        if len(matches) > 1:
            raise ConfigError(f"option {key!r} is ambiguous; write one of {', '.join(matches)}")
        if not matches:
            close = difflib.get_close_matches(key, list(known), n=1) or difflib.get_close_matches(
                key, [k.split(".")[-1] for k in known], n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown option {key!r}; {hint}run 'python -m pipeline train "
                              f"--algo {algo} --help' for the list")
        key = matches[0]
    algos = known[key][2]
    if algo not in algos:
        raise ConfigError(f"option {key!r} applies to algo {', '.join(algos)} only, not "
                          f"{algo}; drop it or choose one of those algorithms")
    return key


def _coerce(key: str, raw, kind):
    """``raw`` (a string from the command line, or a JSON value) as ``kind``."""
    if isinstance(raw, str) and kind is not str:
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return raw.lower() in ("true", "1", "yes")
            if kind is tuple:
                return tuple(int(v) for v in raw.replace("x", ",").split(","))
            return kind(raw)
        except ValueError:
            raise ConfigError(f"option {key}={raw!r}: expected {_kind_name(kind)}") from None
    if kind is tuple and isinstance(raw, list):
        raw = tuple(raw)
    if kind is float and isinstance(raw, int) and not isinstance(raw, bool):
        raw = float(raw)
    if not isinstance(raw, kind) or (kind is int and isinstance(raw, bool)):
        raise ConfigError(f"option {key}={raw!r}: expected {_kind_name(kind)}")
    return raw


def _kind_name(kind) -> str:
    return {tuple: "H,W like 48,64 or 48x64", bool: "true or false"}.get(kind, kind.__name__)


def _set(config: Config, key: str, raw) -> None:
    cls, f, _ = options()[key]
    kind = typing.get_type_hints(cls)[f.name]
    value = _coerce(key, raw, getattr(kind, "__origin__", kind))
    group, _, leaf = key.rpartition(".")
    setattr(getattr(config, group) if group else config, leaf, value)


def preset(algo: str) -> Config:
    """The defaults of ``algo``: the dataclass defaults with its preset applied."""
    config = Config(algo=algorithm(algo).name)
    for key, value in algorithm(algo).preset.items():
        _set(config, key, value)
    return config


def make_config(algo: str = "mindagger", overrides: dict | None = None) -> Config:
    """The preset of ``algo`` with ``overrides`` (strings parsed to each leaf's type), checked."""
    config, given = preset(algo), set()
    for key, raw in (overrides or {}).items():
        if key == "algo":
            raise ConfigError("choose the algorithm with --algo (make train ALGO=...), not algo=")
        given.add(full := resolve(key, config.algo))
        _set(config, full, raw)
    _texture_defaults(config, given)
    from pipeline.config.validate import validate

    validate(config)
    return config


def _texture_defaults(config: Config, given: set[str]) -> None:
    """The maze imitation presets' values for random textures (:data:`RANDOM_TEXTURES`), set
    where ``world.textures`` is not 'static' and the options did not name the key."""
    if config.algo not in MAZE_IMITATION or config.world.textures == "static":
        return
    for key, value in RANDOM_TEXTURES.items():
        if key not in given:
            _set(config, key, value)


def reopen_config(saved: dict, overrides: dict | None = None, allowed=RESUMABLE,
                  source: str = "config.json") -> Config:
    """The config a run saved (``config.json``) with ``overrides`` among ``allowed`` applied;
    a key the run saved under an old name (:data:`RENAMED`) is read as its new key, silently."""
    if not isinstance(saved, dict) or saved.get("algo") not in ALGORITHMS:
        raise ConfigError(f"{source} names no known algo (got {saved.get('algo') if isinstance(saved, dict) else saved!r}); "
                          f"it must be a config.json written by 'make train'")
    algo = saved["algo"]
    keys = {resolve(key, algo): raw for key, raw in (overrides or {}).items()}
    for key in keys:
        if key not in allowed:
            raise ConfigError(f"option {key!r} cannot change here (it fixes the run's data or "
                              f"network); allowed: {', '.join(allowed)}")
    config = Config(algo=algo)
    known = options()
    flat = {RENAMED.get(key, key): value for key, value in _flatten(saved).items()}
    for key, value in ABSENT_MEANS.items():
        if key not in flat and algo in known[key][2]:
            _set(config, key, value)
    for key, value in flat.items():
        if key == "algo":
            continue
        if key not in known or algo not in known[key][2]:
            raise ConfigError(f"{source} holds option {key!r}, which mindagger does not know "
                              f"for algo {algo}; it was written by another version")
        _set(config, key, value)
    for key, raw in keys.items():
        _set(config, key, raw)
    from pipeline.config.validate import validate

    validate(config)
    return config


def _flatten(saved: dict) -> dict:
    out = {}
    for name, value in saved.items():
        if isinstance(value, dict):
            out.update({f"{name}.{leaf}": v for leaf, v in value.items()})
        else:
            out[name] = value
    return out


def parse_overrides(pairs: list[str]) -> dict:
    """``["key=value", ...]`` to a dict; a pair without '=' raises :class:`ConfigError`."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"argument {pair!r} is not key=value (e.g. minutes=5)")
        out[key.strip()] = value.strip()
    return out


def help_text(algo: str) -> str:
    """One line per option of ``algo`` with that algorithm's default and allowed values."""
    config, lines = preset(algo), []
    for key, (_, f, algos) in options().items():
        if algo not in algos or key == "algo":
            continue
        lines.append(f"  {key}={config.get(key)!r}: {f.metadata['help']}{_allowed(f)}")
    if algo in MAZE_IMITATION:
        given = ", ".join(f"{k}={v!r}" for k, v in RANDOM_TEXTURES.items())
        lines.append(f"  with world.textures=random or heldout, unless set: {given}")
    return "\n".join(lines)


def _allowed(f: dataclasses.Field) -> str:
    m = f.metadata
    if m["choices"]:
        return f" (one of {', '.join(m['choices'])})"
    if m["lo"] is None and m["hi"] is None:
        return ""
    lo = "-inf" if m["lo"] is None else m["lo"]
    hi = "inf" if m["hi"] is None else m["hi"]
    return f" (in {'(' if m['lo_open'] else '['}{lo}, {hi}{')' if m['hi_open'] else ']'})"
