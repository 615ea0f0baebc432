# The Omni's native servo rate. Same law and gains as default.yaml; what changes with
# the rate: one physics step per period, and a second velocity-filter stage, because at
# 1 kHz one encoder count per sample is a 0.42 rad/s velocity step.
# omni-hil sim --duration 100: 0.031 mm rms (100 Hz default: 0.042 mm).
extends: default.yaml

loop:
  rate_hz: 1000.0

estimator:
  cutoff_hz: 10.0
  stages: 2

# Timeouts as wall time, not periods: 1.5 periods is 1.5 ms at 1 kHz, below the scheduling
# noise of Python on a general-purpose kernel (README, "Timing on shared machines").
# These keep the 100 Hz preset's 10-30 ms windows; the reply deadline stays half a period.
device:
  watchdog_periods: 10.0              # 10 ms without a fresh command: zero torque

daemon:
  reply_deadline_periods: 1.0         # the device applies the newest command at its next tick
  stale_after_periods: 10.0           # 10 ms without a sample: a stall (FAULT past daemon.ride_through_s)
  max_consecutive_misses: 10          # 10 ms of missed deadlines in a row: FAULT
