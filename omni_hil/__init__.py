"""omni-hil: hardware-in-the-loop control of the PHANToM Omni.

Subpackages, bottom first; each imports only its own layer and those below
(tests/test_layers.py keeps it so):
- config: the one configuration tree (schema, loading, errors); plugins: entry points
- control: one control cycle (kinematics, estimator, reference, laws, safety) and metrics
- protocol: the wire contract and the device side's rules
- runtime: transport, security, realtime, pacing, systemd, statistics, process lifecycle
- recording: the MCAP channels, the recorder, reading logs
- daemon: the parts that decide, the core that composes them, the runner
- tools: what each command does: sim, demo, bench, conformance, replay, analyze, compare, ctl,
  router, robustness, excite, identify, twin
- commands: one module per omni-hil command (its options, messages, exit codes) and COMMANDS,
  the one registry of them
- cli: the omni-hil command: the top-level parser, the registry walk, the one error path
"""

__version__ = "0.2.0.dev0"
