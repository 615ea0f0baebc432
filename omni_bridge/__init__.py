"""omni_bridge: the real device side, a PHANToM Omni through the OpenHaptics HD library.

- hd: the HD library over ctypes, every symbol declared once with its exact types
- joint_map: the HD joint convention ↔ the paper's frame, torques by the dual map
- device: one Omni behind the shared device side's hardware seam
- bridge: the servo callback that serves every configured device, and the Zenoh side
- cli: the omni-bridge command (and --check-pose)
"""
