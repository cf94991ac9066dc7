# The EG-TQC policy node alone (expects a running sim_bridge).
#   egtqc launch launch_configs/policy.launch.yaml checkpoint:=runs/fetch/checkpoint
#   egtqc launch launch_configs/policy.launch.yaml checkpoint:=zoo/walker-walk/checkpoint \
#       task:=dmc:walker-walk     # a committed policy of zoo/ (zoo/README.md), no training
launch:
  - arg:
      name: checkpoint
      description: Checkpoint to load (a run's checkpoint folder, or zoo/<entry>/checkpoint with its task). Required.
  - arg:
      name: task
      default: "fetch:reach"
      description: Task the policy was trained on.
  - arg:
      name: learning
      default: "true"
      description: Keep learning online from the transitions the node sees.
  - arg:
      name: deterministic
      default: "false"
      description: Act with the mean action instead of sampling.
  - arg:
      name: updates_per_step
      default: "1"
      description: Learner updates per environment step while learning.
  - arg:
      name: autostart
      default: "true"
      description: The node configures and activates itself at start; false leaves it unconfigured for a lifecycle manager (`ros2 lifecycle set`).
  - arg:
      name: use_sim_time
      default: "false"
      description: Stamp messages and run the watchdog and status periods on the simulator's /clock instead of the wall clock.
  - node:
      pkg: egtqc_node
      exec: egtqc_node
      name: egtqc_policy
      output: screen
      args: "--task $(var task) --checkpoint $(var checkpoint)"
      param:
        - name: learning
          value: $(var learning)
        - name: deterministic
          value: $(var deterministic)
        - name: updates_per_step
          value: $(var updates_per_step)
        - name: autostart
          value: $(var autostart)
        - name: use_sim_time
          value: $(var use_sim_time)
