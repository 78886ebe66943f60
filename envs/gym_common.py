"""What the Gymnasium envs (:mod:`envs.gym_env`, :mod:`envs.buzzwire.interfaces`) share for an
outside learner: which keys the observation holds (``obs_keys``; one key gives that key's
plain space, e.g. a ``Box`` for ``obs_keys=("pixels",)``), the course (layout or wire) chosen at
reset (``reset(options={"layout": i or name})``), the expert's label of the current state
(``expert_label()``, what :class:`envs.outside.ExpertPolicy` reads) and a check of the view
against a named outside network (``view_for="NatureCNN"``).
"""

from __future__ import annotations

import operator

import gymnasium
from gymnasium import spaces

#: The keys ``reset(options=...)`` takes; any other raises (an option is never ignored).
RESET_OPTIONS = ("layout",)
#: Smallest (height, width) of ``pixels`` an outside network takes. Stable-Baselines3's
#: ``NatureCNN`` (the feature extractor of ``CnnPolicy`` and, per image key, of
#: ``MultiInputPolicy``): 8x8 stride 4, 4x4 stride 2 and 3x3 stride 1 need 36 pixels a side.
MIN_VIEWS = {"NatureCNN": (36, 36)}


def observation_keys(available: spaces.Dict, obs_keys, hidden: tuple[str, ...]) -> tuple:
    """The keys of the observation: ``obs_keys`` (checked against ``available``), or all of
    ``available`` where it is None. ``hidden``: keys that exist but are only in ``info``
    (named in the error, with the option that reveals them)."""
    if obs_keys is None:
        return tuple(available.spaces)
    if isinstance(obs_keys, str):
        obs_keys = (obs_keys,)
    keys = tuple(obs_keys)
    unknown = [k for k in keys if k not in available.spaces]
    if not keys or unknown:
        hint = [k for k in unknown if k in hidden]
        more = (f"; {hint} are privileged (in info): make the env with privileged_obs=True to "
                "observe them") if hint else ""
        raise ValueError(f"obs_keys={keys!r}: {'no key given' if not keys else f'unknown {unknown}'}"
                         f"; this env observes {list(available.spaces)}{more}")
    if len(set(keys)) != len(keys):
        raise ValueError(f"obs_keys={keys!r} names a key twice")
    return keys


def observation_space(available: spaces.Dict, keys: tuple) -> spaces.Space:
    """The space of the observation of ``keys``: one key's own space, else a ``Dict``."""
    if len(keys) == 1:
        return available[keys[0]]
    return spaces.Dict({k: available[k] for k in keys})


def observation(full: dict, keys: tuple):
    """The observation of ``keys`` from the task's full observation."""
    return full[keys[0]] if len(keys) == 1 else {k: full[k] for k in keys}


def check_view(shape: tuple, network: str | None, option_hint: str) -> None:
    """Raise ``ValueError`` where the ``(H, W, 3)`` view is too small for ``network`` (a key
    of :data:`MIN_VIEWS`); ``option_hint`` says how to render a larger one."""
    if network is None:
        return
    if network not in MIN_VIEWS:
        raise ValueError(f"view_for={network!r} is unknown; use one of {sorted(MIN_VIEWS)} or None")
    (h, w), (min_h, min_w) = shape[:2], MIN_VIEWS[network]
    if h < min_h or w < min_w:
        raise ValueError(f"the view is {h}x{w} pixels; {network} takes at least {min_h}x{min_w} "
                         f"(its 8x8/4, 4x4/2, 3x3/1 convolutions): {option_hint}")


def reset_layout(options: dict | None, names: list[str]) -> int | None:
    """The course index ``reset(options=...)`` asks for (None: the env's own choice).
    ``options["layout"]`` is an index into the suite or a course's name; an unknown key or
    course raises ``ValueError`` naming the valid ones."""
    if not options:
        return None
    if not isinstance(options, dict):
        raise TypeError(f"reset(options={options!r}): options must be a dict, e.g. "
                        "{'layout': 3}")
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"reset(options=...) got unknown keys {unknown}; this env takes "
                         f"{list(RESET_OPTIONS)} ({{'layout': index or name}})")
    choice = options.get("layout")
    if choice is None:
        return None
    count = len(names)
    if isinstance(choice, str):
        if choice not in names:
            shown = names[:5] + (["..."] if count > 5 else [])
            raise ValueError(f"reset(options={{'layout': {choice!r}}}): no course of that name "
                             f"in this suite of {count} ({shown}); give a name of the suite or "
                             f"an index 0..{count - 1}")
        return names.index(choice)
    try:
        index = operator.index(choice)
    except TypeError:
        raise ValueError(f"reset(options={{'layout': {choice!r}}}): give an index 0..{count - 1}"
                         " or a course's name") from None
    if isinstance(choice, bool) or not 0 <= index < count:
        raise ValueError(f"reset(options={{'layout': {choice!r}}}) is out of range: the suite "
                         f"has {count} courses (0..{count - 1})")
    return index


class LabelledEnv(gymnasium.Env):
    """Keeps the expert's label of the current state (set by the env at each reset and step)."""

    _label: int | None = None

    def expert_label(self) -> int:
        """The expert's action for the state the last ``reset``/``step`` returned (the
        ``info["expert_action"]`` of that call): what :class:`envs.outside.ExpertPolicy`
        reads, in this process or through a vector env's ``call``/``env_method``."""
        if self._label is None:
            raise RuntimeError("expert_label() before the first reset(): reset the env first")
        return self._label
