"""Physical readings of effect parameters: what an engineer would quote.

Each reading is the parameter times a factor from the rig, so its sigma scales the same way;
every effect declares its readings in the registry (``fitting.effects``, the campaign trends
in ``fitting._terms``). Signs follow docs/contracts.md: pitch alpha = theta, yaw beta = -psi,
so a yaw moment coefficient enters beta'' with a minus sign (as Cnb does in K8).
"""

from fitting._terms import EFFECTS, TRENDS


def readings(name, value, std, rig):
    """A physical reading of parameter ``name`` as (label, value, std, unit), or None."""
    effect = EFFECTS.get(name.split(".", 1)[0]) or TRENDS.get(name.split(".", 1)[0])
    reading = effect.readings.get(name) if effect is not None else None
    return reading.of(value, std, rig) if reading is not None else None
