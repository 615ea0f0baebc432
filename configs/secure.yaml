# Through a Zenoh router with users, passwords and access control (docs/security.md).
# Run `omni-hil router --config configs/secure.yaml` (or zenohd with the config that
# `omni-hil router --print-config` prints) before the bridge and the daemon.
extends: default.yaml

transport:
  mode: client                          # every process talks to the router, and only to it
  daemon:
    connect: ["tcp/127.0.0.1:7449"]
    listen: []                          # no listener: nobody reaches the daemon past the router
  device:
    connect: ["tcp/127.0.0.1:7449"]
    listen: []

security:
  enabled: true
