# Simulation bridge and policy together, optionally recording both.
#   egtqc launch launch_configs/system.launch.yaml checkpoint:=runs/fetch/checkpoint \
#       record:=runs/fetch/rec duration:=60
# record:='' (the default) records nothing; duration:=0 (the default) runs until stopped.
launch:
  - arg:
      name: checkpoint
      description: Checkpoint to load (a run's checkpoint folder). Required.
  - arg:
      name: task
      default: "fetch:reach"
      description: Task to simulate and act in.
  - arg:
      name: realtime
      default: "true"
      description: true paces the simulation at wall-clock speed; false steps as fast as it can.
  - arg:
      name: learning
      default: "true"
      description: Keep learning online.
  - arg:
      name: deterministic
      default: "false"
      description: Act with the mean action instead of sampling.
  - arg:
      name: updates_per_step
      default: "1"
      description: Learner updates per environment step while learning.
  - arg:
      name: record
      default: ""
      description: Folder to record into (MCAP); empty records nothing.
  - arg:
      name: duration
      default: "0"
      description: Seconds to run before both nodes exit on their own; 0 runs until stopped.
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      output: screen
      args: "--task $(var task) --record '$(var record)' --duration $(var duration)"
      param:
        - name: realtime
          value: $(var realtime)
  - node:
      pkg: egtqc_node
      exec: egtqc_node
      name: egtqc_policy
      output: screen
      args: "--task $(var task) --checkpoint $(var checkpoint) --record '$(var record)' --duration $(var duration)"
      param:
        - name: learning
          value: $(var learning)
        - name: deterministic
          value: $(var deterministic)
        - name: updates_per_step
          value: $(var updates_per_step)
