"""The value types every layer shares: a 3-vector (one per joint, or x, y, z) and its zero."""

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
