# The classical baseline: operational-space PD with gravity compensation from the
# nominal model, on the same trajectory and device, for comparison with the paper's law.
extends: default.yaml

controller:
  law: pd_gravity
