"""device_emulator: the emulated PHANToM Omni.

- dynamics: the rigid-body model (M, C, G, friction, hard stops), pure functions
- plant: RK4 integration, device torque clamp, encoder quantisation and noise
- cli: the omni-emulator command
"""
