"""The four discrete actions of every navigation world, defined once.

Index ``i`` of an action vector (logits, probabilities, labels) means ``ACTION_NAMES[i]``.
``COMMANDS[i]`` is its (forward, turn) drive command: +1 forward / -1 reverse, +1 turns left
(counter-clockwise). The worlds are mirror-symmetric: mirroring a view left-right swaps the
two turns (:data:`MIRRORED`). Turning one way right after turning the other undoes the last
step (:data:`REVERSAL`).
"""

FORWARD, REVERSE, TURN_LEFT, TURN_RIGHT = range(4)
NUM_ACTIONS = 4
ACTION_NAMES = ("forward", "reverse", "turn left", "turn right")
COMMANDS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
#: The action of the mirrored world: ``MIRRORED[a]`` (left and right turns swapped).
MIRRORED = (FORWARD, REVERSE, TURN_RIGHT, TURN_LEFT)
#: The turn that undoes each turn: ``{TURN_LEFT: TURN_RIGHT, TURN_RIGHT: TURN_LEFT}``.
REVERSAL = {TURN_LEFT: TURN_RIGHT, TURN_RIGHT: TURN_LEFT}


def describe(action: int) -> str:
    """``'2 (turn left)'``; raises ``ValueError`` naming the valid range for a bad index."""
    if not 0 <= int(action) < NUM_ACTIONS:
        raise ValueError(f"action={action} is out of range; use " + ", ".join(
            f"{i} {name}" for i, name in enumerate(ACTION_NAMES)))
    return f"{int(action)} ({ACTION_NAMES[int(action)]})"
