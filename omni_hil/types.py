"""The value types every layer shares: a 3-vector (one per joint, or x, y, z) and its zero,
and the base of the enums whose members are names on the wire, in status and in logs."""

from enum import Enum

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


class Named(str, Enum):
    """An enum whose members are their names: a member equals its name, and ``str()``,
    f-strings, ``json`` and ``orjson`` give the bare name on every Python the project
    supports (3.10 on; 3.11's StrEnum would leave 3.10 out)."""

    def __str__(self) -> str:
        return self.value
