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
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      output: screen
      args: "--task $(var task)"
      param:
        - name: realtime
          value: $(var realtime)
