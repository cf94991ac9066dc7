# A fleet on one machine: `robots` robots (sim_bridge + the policy node in its edge role, each
# pair in its namespace robot0, robot1, ...) feeding one fleet learner (egtqc_learner), which
# publishes its policy versions back to every edge.
#   egtqc launch launch_configs/fleet.launch.yaml robots:=4 duration:=120 record:=runs/fleet
# Robot k's simulator and policy sampling use seed k; all robots have the same `dynamics`.
# With `record`, robot k's two nodes record into RECORD/robotk/{sim_bridge,egtqc_policy}.
# The learner prints its counts per robot on exit and publishes them on /diagnostics.
launch:
  - arg:
      name: robots
      default: "2"
      description: How many robots (1 to 4).
  - arg:
      name: checkpoint
      default: "$(dirname)/../zoo/fetch-reach/checkpoint"
      description: The checkpoint the fleet starts from (the learner trains on from it, the edges serve it until the learner's first version).
  - arg:
      name: task
      default: "fetch:reach"
      description: Task to simulate and act in (the checkpoint's).
  - arg:
      name: dynamics
      default: "none"
      description: Every robot's dynamics shift, KEY=VALUE[,KEY=VALUE…] (none - the nominal task).
  - arg:
      name: realtime
      default: "true"
      description: Robots step in real time (false - lockstep, as fast as each loop goes).
  - arg:
      name: updates_per_step
      default: "1"
      description: The learner's gradient updates per stored transition (of all robots together).
  - arg:
      name: sync_interval
      default: "50"
      description: Updates between two policy versions the learner publishes.
  - arg:
      name: save_directory
      default: ""
      description: Where the learner saves its checkpoint on exit; empty saves nothing.
  - arg:
      name: record
      default: ""
      description: Folder the robots record into (one subfolder each); empty records nothing.
  - arg:
      name: duration
      default: "0"
      description: Seconds to run before every node exits on its own; 0 runs until stopped.
  - arg:
      name: learner
      default: "true"
      description: Start the fleet learner here (false - it runs on another host, reached through `network`).
  - arg:
      name: network
      default: "loopback"
      description: DDS interfaces of every node (loopback, all, or addresses; another host's learner needs this host's address).
  - node:
      pkg: egtqc_node
      exec: egtqc_learner
      name: egtqc_learner
      output: screen
      if: $(var learner)
      args: "--checkpoint $(var checkpoint) --updates-per-step $(var updates_per_step) --sync-interval $(var sync_interval) --save-directory '$(var save_directory)' --network $(var network) --duration $(var duration)"
  - include:
      file: "$(dirname)/fleet_robot.launch.yaml"
      arg:
        - name: robot
          value: robot0
        - name: seed
          value: "0"
        - name: checkpoint
          value: $(var checkpoint)
        - name: task
          value: $(var task)
        - name: dynamics
          value: $(var dynamics)
        - name: realtime
          value: $(var realtime)
        - name: record
          value: $(var record)
        - name: duration
          value: $(var duration)
        - name: network
          value: $(var network)
  - include:
      file: "$(dirname)/fleet_robot.launch.yaml"
      if: "$(eval '$(var robots) > 1')"
      arg:
        - name: robot
          value: robot1
        - name: seed
          value: "1"
        - name: checkpoint
          value: $(var checkpoint)
        - name: task
          value: $(var task)
        - name: dynamics
          value: $(var dynamics)
        - name: realtime
          value: $(var realtime)
        - name: record
          value: $(var record)
        - name: duration
          value: $(var duration)
        - name: network
          value: $(var network)
  - include:
      file: "$(dirname)/fleet_robot.launch.yaml"
      if: "$(eval '$(var robots) > 2')"
      arg:
        - name: robot
          value: robot2
        - name: seed
          value: "2"
        - name: checkpoint
          value: $(var checkpoint)
        - name: task
          value: $(var task)
        - name: dynamics
          value: $(var dynamics)
        - name: realtime
          value: $(var realtime)
        - name: record
          value: $(var record)
        - name: duration
          value: $(var duration)
        - name: network
          value: $(var network)
  - include:
      file: "$(dirname)/fleet_robot.launch.yaml"
      if: "$(eval '$(var robots) > 3')"
      arg:
        - name: robot
          value: robot3
        - name: seed
          value: "3"
        - name: checkpoint
          value: $(var checkpoint)
        - name: task
          value: $(var task)
        - name: dynamics
          value: $(var dynamics)
        - name: realtime
          value: $(var realtime)
        - name: record
          value: $(var record)
        - name: duration
          value: $(var duration)
        - name: network
          value: $(var network)
