# The EG-TQC policy node alone (expects a running sim_bridge).
#   egtqc launch launch_configs/policy.launch.yaml checkpoint:=runs/fetch/checkpoint
launch:
  - arg:
      name: checkpoint
      description: Checkpoint to load (a run's checkpoint folder). Required.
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
