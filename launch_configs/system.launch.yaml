# Simulation bridge and policy together, optionally recording both.
#   egtqc launch launch_configs/system.launch.yaml checkpoint:=runs/fetch/checkpoint \
#       record:=runs/fetch/rec duration:=60
# record:='' (the default) records nothing; duration:=0 (the default) runs until stopped.
# Without checkpoint:=, the committed fetch:reach policy of zoo/ runs (no training needed):
#   egtqc launch launch_configs/system.launch.yaml
#   egtqc launch launch_configs/system.launch.yaml checkpoint:=zoo/walker-walk/checkpoint \
#       task:=dmc:walker-walk
# (zoo/README.md lists the policies; an installed copy of this file is not next to zoo/, so
# there pass checkpoint:= explicitly.)
launch:
  - arg:
      name: checkpoint
      default: "$(dirname)/../zoo/fetch-reach/checkpoint"
      description: Checkpoint to load (a run's checkpoint folder, or zoo/<entry>/checkpoint with its task). Default the zoo's fetch:reach policy; its online checkpoint is saved beside it (zoo/fetch-reach/checkpoint-online, ignored by git).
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
  - arg:
      name: autostart
      default: "true"
      description: Both nodes configure and activate themselves at start; false leaves them unconfigured for a lifecycle manager (`ros2 lifecycle set`).
  - arg:
      name: use_sim_time
      default: "false"
      description: egtqc_policy stamps its messages and runs its watchdog and status periods on sim_bridge's /clock (sim_bridge stamps its diagnostics with its own simulated time).
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      output: screen
      args: "--task $(var task) --record '$(var record)' --duration $(var duration)"
      param:
        - name: realtime
          value: $(var realtime)
        - name: autostart
          value: $(var autostart)
        - name: use_sim_time
          value: $(var use_sim_time)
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
        - name: autostart
          value: $(var autostart)
        - name: use_sim_time
          value: $(var use_sim_time)
