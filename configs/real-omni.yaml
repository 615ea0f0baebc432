# A real Omni through omni-bridge: the default law, gains and safety, without the
# emulator's section (its physics do not describe a real arm). Extend it per lab:
#   extends: /opt/omni-hil/configs/real-omni.yaml
#   transport: {device: {listen: ["tcp/192.168.1.20:7447"], connect: []}, ...}
# and check bridge.devices[].joint_map on the unit (omni-bridge --check-pose).
extends: default.yaml

emulator: null
