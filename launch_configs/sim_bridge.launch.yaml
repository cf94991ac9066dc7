# The MuJoCo simulation bridge alone.
#   ros2 launch launch_configs/sim_bridge.launch.yaml task:=dmc:walker-walk
#   egtqc launch launch_configs/sim_bridge.launch.yaml realtime:=false
launch:
  - arg:
      name: task
      default: "fetch:reach"
      description: Task to simulate (see `egtqc env list`).
  - arg:
      name: realtime
      default: "true"
      description: true paces the simulation at wall-clock speed; false steps as fast as it can.
  - arg:
      name: autostart
      default: "true"
      description: The bridge configures (builds the task) and activates (steps) itself at start; false leaves it unconfigured for a lifecycle manager.
  - arg:
      name: use_sim_time
      default: "false"
      description: Stamp /diagnostics and lifecycle events with the simulated time the bridge publishes on /clock.
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      output: screen
      args: "--task $(var task)"
      param:
        - name: realtime
          value: $(var realtime)
        - name: autostart
          value: $(var autostart)
        - name: use_sim_time
          value: $(var use_sim_time)
