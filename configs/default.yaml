# omni-hil default configuration: the paper's law (Eq. 9, 19-22) with the paper's printed
# gains, on the emulated PHANToM Omni at 100 Hz.
#
# Why torque_unit_nm is 0.035 and not 1: the paper does not state the unit behind its
# gains. Read as N·m, the velocity feedback (K + I) >= 1 N·m·s/rad against joint inertias
# near 1e-3 kg·m² at dt = 10 ms is far past the discrete-time stability bound
# (gain·dt/M ≈ 11 against 2): it saturates or diverges (configs/paper.yaml shows it).
# 0.035 and the estimator below are the most robust choice found over the family of
# plausible plants (`omni-hil robustness`, docs/robustness.md): at 100 Hz no torque unit
# holds every plant of it; 1 kHz (configs/1khz.yaml) does. See docs/controllers.md
# "The paper's gains".
#
# Units are in every key's name; omni_hil/config/ documents each field.

loop:
  rate_hz: 100.0
  error_window_s: 20.0                  # the summary's error metrics: the last 20 s of the run

device:
  counts_per_rev: 15000                 # public raw driver: ≈ 4.19e-4 rad per count
  torque_limit_nm: [0.200, 0.350, 0.200]  # OpenHaptics joint-torque example clamp
  # Paper frame (θ2 from horizontal, θ3 absolute from the downward vertical). Assumed:
  # they contain θ(0) and the whole Eq. 42 trajectory, and stay near the HD ranges.
  joint_min_rad: [-0.98, -0.60, -1.00]
  joint_max_rad: [0.98, 1.75, 1.30]
  # The linkage bounds the elbow θ3 − θ2 (HD: J3 − J2 ∈ [−0.81, 1.25]). Assumed here in the
  # paper's frame: it contains θ(0) (−0.24) and the trajectory ([−0.73, −0.11]) and keeps
  # away from θ3 − θ2 = ±π/2, where J is singular.
  elbow_min_rad: -1.20
  elbow_max_rad: 0.90
  watchdog_periods: 3.0                 # device side: zero torque unless the newest command answers a state this recent

kinematics:
  l1_m: 0.133
  l2_m: 0.133
  ly_m: 0.023
  lz_m: 0.168
  max_condition_number: 30.0            # Frobenius; 2.5-4.5 along the paper's trajectory

estimator:                              # at 100 Hz the filter's lag is what destabilises a light or
  cutoff_hz: 45.0                       # frictionless arm (10 Hz: a limit cycle at the torque limits);
  stages: 1                             # 45 Hz is nearly the bare backward difference (docs/robustness.md)

reference:                              # paper Eq. 42
  x_amplitude_m: 0.05
  x_rate_per_s: 0.05
  circle_center_yz_m: [-0.05, -0.05]
  circle_radius_m: 0.02
  circle_rate_rad_s: 0.05
  blend_s: 4.0

controller:
  law: robust_adaptive
  robust_adaptive:                      # gains as printed in the paper, Sec. 6
    alpha_per_s: [40.0, 30.0, 20.0]
    beta: [0.1, 0.1, 0.1]
    gamma_per_s: [0.1, 0.1, 0.1]
    k: [0.12, 0.03, 0.02]
    adaptation_gain: [2.0, 2.0]
    torque_unit_nm: 0.035               # the most robust at 100 Hz over the family (docs/robustness.md)
    phi_hat0_m: [0.120, 0.145]          # not given in the paper: about 10 % off the true 0.133
    phi_min_m: [0.100, 0.100]
    phi_max_m: [0.160, 0.160]
  pd_gravity:
    kp_n_per_m: [100.0, 100.0, 100.0]
    kd_n_s_per_m: [3.0, 3.0, 3.0]
    gravity_nm: [0.0814, 0.0486]        # g (m2 lc2 + m3 l1), g m3 lc3 of the nominal model

safety:
  torque_limit_nm: [0.200, 0.350, 0.200]
  # 200 mN·m per 10 ms cycle (20 per ms at 1 kHz): full scale takes at least two cycles.
  # A healthy run never reaches it (at most 3.8 N·m/s, `omni-hil sim`); it binds only after
  # a disturbance, and there it is a rate limiter inside the loop: at 5 N·m/s the catch of an
  # arm that fell while the device's watchdog had zeroed it (a stall of 50-70 ms and more)
  # oscillated into joint_velocity; at 20 a 100 ms stall is caught (docs/timing.md "Timing on shared machines: stalls").
  slew_limit_nm_per_s: [20.0, 20.0, 20.0]
  max_joint_velocity_rad_s: 8.0
  workspace_min_m: [-0.25, -0.25, -0.30]
  workspace_max_m: [0.25, 0.20, 0.20]
  anti_windup: true
  device_time_tolerance_periods: 1.0   # a device clock that jumps is not one to integrate on

transport:
  key_prefix: omni
  device_id: omni0
  mode: peer
  multicast_scouting: false
  low_latency: false                    # Zenoh's low-latency transport (configs/1khz.yaml turns it on)
  reconnect_initial_s: 0.1
  reconnect_max_s: 1.0
  daemon:                               # the controller connects to the device side,
    connect: ["tcp/127.0.0.1:7447"]
    listen: ["tcp/127.0.0.1:7448"]      # and listens for omni-hil ctl
  device:                               # ... to the device side, which listens
    connect: []
    listen: ["tcp/127.0.0.1:7447"]

security:                               # off: peers on loopback. configs/secure.yaml turns it on
  enabled: false
  tls: false                            # configs/secure-tls.yaml: mutual TLS as well
  ca_file: ca.pem
  router:
    listen: ["tcp/127.0.0.1:7449"]
    users_file: zenoh-users.txt         # user:password lines, read by the router only
    cert_file: router.pem
    key_file: router.key
  controller: {user: omni-controller, password_file: controller.password,
               cert_file: omni-controller.pem, key_file: omni-controller.key}
  device: {user: omni-bridge, password_file: bridge.password,
           cert_file: omni-bridge.pem, key_file: omni-bridge.key}
  operator: {user: omni-operator, password_file: operator.password,
             cert_file: omni-operator.pem, key_file: omni-operator.key}

daemon:
  stale_after_periods: 1.5
  reply_deadline_periods: 0.5
  max_consecutive_misses: 3
  max_out_of_order_samples: 2          # a stray duplicate or two a run are tolerated; a stream of them is a second publisher
  start_at_rest_window_s: 0.2          # enable waits (ARMED) until the arm is still: no start on a falling or swinging arm
  start_at_rest_motion_rad: 0.01       # ≈ 24 counts, 1.3 mm at the tip of a 0.13 m link; well above encoder noise
  start_at_rest_timeout_s: 5.0         # not still within 5 s of enable: back to IDLE (enable again)
  ride_through_s: 0.25                 # a stall of the OS or the link shorter than this is ridden through
  max_stalls: 5                        # ... but not more than 5 the device zeroed (the arm fell) within a minute
  stall_window_s: 60.0
  status_rate_hz: 10.0
  ctl_timeout_s: 2.0

realtime:                               # all off: opt in on a machine that allows them
  sched_fifo_priority: 0
  lock_memory: false
  daemon_cpus: []
  emulator_cpus: []
  gil_switch_interval_s: 0.0005         # Python's 5 ms lets a Zenoh callback wait whole periods for the GIL

recording:
  enabled: true
  compression: zstd
  chunk_interval_s: 0.5                 # after kill -9 the log is readable up to ≤ 0.5 s before
  queue_records: 20000
  rotate_max_bytes: 1000000000
  rotate_max_s: 3600.0
  viz_rate_hz: 50.0
  on_write_error: continue
  foxglove_port: 8765
  writer_sched: idle                    # the daemon's recorder process (omni_hil/recording/recorder_process.py) yields to the loop
  writer_nice: 10

emulator:
  mode: realtime
  spin_s: 0.0002
  lockstep_resend_s: 0.05
  docked_until_enabled: true
  initial_q_rad: [0.0, -0.26, -0.5]     # paper, Sec. 6
  physics_dt_s: 0.001
  plant:                                # plausible, not identified (docs/emulator.md "The emulated arm")
    l1_m: 0.133
    l2_m: 0.133
    m2_kg: 0.035
    lc2_m: 0.066
    i2p_kgm2: 4.0e-5
    i2t_kgm2: 4.0e-5
    i2l_kgm2: 3.0e-6
    m3_kg: 0.045
    lc3_m: 0.110
    i3p_kgm2: 6.0e-5
    i3t_kgm2: 6.0e-5
    i3l_kgm2: 5.0e-6
    i1_kgm2: 2.0e-4
    rotor_inertia_kgm2: [1.0e-4, 1.0e-4, 1.0e-4]
    gravity_mps2: 9.81
  friction:
    viscous_nm_s_per_rad: [5.0e-4, 5.0e-4, 5.0e-4]
    coulomb_nm: [0.01, 0.01, 0.01]
    tanh_velocity_rad_s: 0.01
  hard_stop:
    stiffness_nm_per_rad: 50.0
    damping_nm_s_per_rad: 0.2
  noise:
    encoder_sigma_counts: 0.0
    seed: 1
  mismatch:
    payload_kg: 0.0

bridge:                                 # omni-bridge: a real Omni through OpenHaptics (docs/real-omni.md)
  library: null                         # null: libHD.so on the loader's path (omni-bridge: Linux only)
  servo_rate_hz: 1000.0                 # the Omni's servo loop; a state every 1000 / loop.rate_hz ticks
  calibration_styles: [auto, inkwell, encoder_reset]   # preference, as the ROS drivers choose; encoder_reset only at start (--calibrate)
  check_pose_rate_hz: 5.0
  inkwell_theta_rad: [0.0, -0.26, -0.5]   # the paper's θ(0): the experiment starts from the inkwell
  stop_zero_ticks: 20                   # on stop: 20 ms of zero torque, then the scheduler stops
  # The unit's limits. The vendor rates the Omni at 3.3 N peak and 0.88 N continuous at the
  # tip (HD_NOMINAL_MAX_FORCE, ..._CONTINUOUS_FORCE, read at open): at the 0.133 m links that
  # is 0.44 and 0.117 N·m. device.torque_limit_nm is the peak clamp; the bridge refuses one
  # above the unit's rating. A joint holds it at most peak_time_s, then falls to continuous.
  rated_force_lever_m: [0.133, 0.133, 0.133]
  continuous_torque_nm: null            # null: the unit's continuous rating at the lever
  peak_time_s: 1.0                      # an assumption: no published i²t figure for the Omni
  motor_warm_fraction: 0.8              # normalised temperature: the warm-motors bit before the library's
  motor_temperature_change_min: 1.0e-6  # a spread below this over the run: the temperature never changed
  motor_temperature_flat_after_s: 10.0  # ... said once torque has been on this long (a USB Touch: flat at ~1e-10)
  pose_tolerance_mm: 5.0                # the position interlock (docs/real-omni.md)
  disable_device_on_exit: auto          # skipped on FireWire models, where it crashes
  servo_cpus: []                        # the HD servo thread's CPUs, set from its first tick; []: left as it is
  devices:
    - device_id: null                   # null: transport.device_id
      hd_device_name: null              # null: HD_DEFAULT_DEVICE
      joint_map:                        # from public sources (below); CHECK ON THE UNIT: --fit-joint-map, --check-pose
        # sign: the HD position frame is the paper's, turret unsigned (s1 = +1):
        #  - WPI-AIM ros_geomagic, device_node.cpp: publishes HD_CURRENT_POSITION unchanged, and its
        #    pose at q = 0, (0, -110, -35) mm, is f(0) of Eq. 40 (ly 23 mm, lz 168 mm);
        #  - Ubitrack, FWKinematicPhantom: x = -sin(q0) * reach, Eq. 40 with s1 = +1.
        # The ROS drivers' negated turret (Geomagic_Touch_ROS_Drivers: waist = -j0) is their URDF's
        # convention, not the HD frame's; the old default -1 came from it. The fit decides on the unit
        # (the interlock cannot tell near θ1 = 0: docs/real-omni.md), and only a torque on the unit
        # shows which way a joint's torque turns it.
        sign: [1, 1, 1]
        offset_rad: [0.0, 0.0, 0.0]
        hd_elbow: absolute              # OpenHaptics reports θ3 absolute, like the paper (ROS: j2 − j1 is relative)
        frame_offset_mm: [0.0, 0.0, 0.0]  # HD_CURRENT_POSITION − 1000 f(θ): measure it with --fit-joint-map

sim:                                    # the lock-step sim only (omni-hil sim, robustness, twin)
  plant: emulator                       # an omni_hil.plants entry point: this one is device_emulator's
  plant_config: null                    # a plugin plant's own section (its Config validates it)
  command_delay_periods: 0.0            # the command takes effect this long after its state (1: the next tick)
