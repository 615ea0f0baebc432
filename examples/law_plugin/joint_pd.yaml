# The default setup with the example law plugin (examples/law_plugin) in place of the
# paper's law. Install the plugin first (pip install examples/law_plugin), then:
#   omni-hil sim --config examples/law_plugin/joint_pd.yaml
# joint_pd takes its gravity model from controller.pd_gravity.gravity_nm (the default's).
extends: default.yaml                  # beside this file, else the shipped default

controller:
  law: joint_pd
  joint_pd:
    kp_nm_per_rad: [1.0, 1.0, 1.0]
    kd_nm_s_per_rad: [0.02, 0.02, 0.02]
    ki_nm_per_rad_s: [1.0, 1.0, 1.0]
    max_disturbance_nm: [0.05, 0.05, 0.05]
