# The Omni's native servo rate. Same law and printed gains as default.yaml; what changes
# with the rate: one physics step per period, a second velocity-filter stage (at 1 kHz one
# encoder count per sample is a 0.42 rad/s velocity step), and torque_unit_nm 0.05, with
# which every plant of `omni-hil robustness --config 1khz` holds (docs/robustness.md).
# omni-hil sim --duration 100: 0.045 mm rms (100 Hz default: 0.050 mm).
extends: default.yaml

loop:
  rate_hz: 1000.0

estimator:                            # 30 Hz: above the velocity loop's bandwidth (at 10 Hz the lag
  cutoff_hz: 30.0                     # limit-cycles a frictionless arm; 20 Hz the lightest late one);
  stages: 2                           # two stages for the counts

transport:
  low_latency: true                   # no transmission queue and thread hand-off per put, on both ends
                                      # that enable it: about 15% off the reply latency (docs/timing.md)

controller:
  step: compiled                      # the same cycle in C, bit-identical: about 3x faster (docs/timing.md)
  robust_adaptive:
    torque_unit_nm: 0.05              # at 1 kHz every plant of the family holds with 0.05 (docs/robustness.md)

# Timeouts as wall time, not periods: 1.5 periods is 1.5 ms at 1 kHz, below the scheduling
# noise of Python on a general-purpose kernel (docs/timing.md, "Timing on shared machines").
# These keep the 100 Hz preset's 10-30 ms windows; the reply deadline is one period (below).
device:
  watchdog_periods: 10.0              # 10 ms without a fresh command: zero torque

safety:
  # 40 mN·m per 1 ms cycle (full scale in 9 ms). At 20 N·m/s the catch after a 100 ms stall
  # the device zeroed held for 2-3 s, then oscillated into joint_velocity at this rate
  # (`omni-hil sim --config configs/1khz.yaml --stall 7.3:0.1 --duration 12`); at 40 it settles.
  slew_limit_nm_per_s: [40.0, 40.0, 40.0]

daemon:
  reply_deadline_periods: 1.0         # the device applies the newest command at its next tick
  stale_after_periods: 10.0           # 10 ms without a sample: a stall (FAULT past daemon.ride_through_s)
  max_consecutive_misses: 10          # 10 ms of missed deadlines in a row: FAULT

recording:
  batch_records: 10                   # records go to the recorder process 10 at a time: its wake-ups
                                      # and the loop's pickling cost the 1 kHz loop half its misses
                                      # (docs/timing.md); a kill -9 of the daemon loses <= 10 ms more
