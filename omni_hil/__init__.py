"""omni-hil: hardware-in-the-loop control of the PHANToM Omni.

Where each responsibility lives:
- config: the one configuration tree (schema, loading, errors)
- kinematics: Eq. 40-41, pure functions
- estimator: joint velocity from encoder counts
- reference: the paper's x_d(t) and the start blend
- controller: the control laws (paper, PD baseline), pure functions
- safety: the single place a torque is made safe, applied last
- step: one control cycle, shared by sim, daemon and replay
- sim: lock-step simulation with the emulator's plant
- summary: run metrics
- cli: the omni-hil command
"""

__version__ = "0.1.0"
