# The paper's experiment exactly as printed (Sec. 6): the same gains as default.yaml,
# the law's output read as N·m (torque_unit_nm = 1), and no start blend: the run starts
# with the ~110 mm error the paper reports as an "initial jerk".
#
# On the emulated Omni at 100 Hz this saturates and goes unstable (see docs/controllers.md, "The
# paper's gains"); the safety layer then faults and the summary says so. Kept to show it.
extends: default.yaml

reference:
  blend_s: 0.0

controller:
  robust_adaptive:
    torque_unit_nm: 1.0
