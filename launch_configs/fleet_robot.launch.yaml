# One robot of a fleet (included by fleet.launch.yaml): a sim_bridge and the policy node in
# its edge role, both in the namespace /<robot>, their loop on /<robot>/observation and
# /<robot>/commands; the node streams its experience to the fleet learner as robot <robot>
# and serves the learner's policy versions.
launch:
  - arg:
      name: robot
      default: "robot0"
      description: The robot's fleet id, also its namespace (robot0, robot1, ...).
  - arg:
      name: checkpoint
      description: The checkpoint the fleet starts from.
  - arg:
      name: task
      default: "fetch:reach"
      description: Task to simulate and act in (the checkpoint's).
  - arg:
      name: seed
      default: "0"
      description: Seed of this robot's simulator resets and of its policy's sampling.
  - arg:
      name: dynamics
      default: "none"
      description: This robot's dynamics shift, KEY=VALUE[,KEY=VALUE…] (none - the nominal task).
  - arg:
      name: realtime
      default: "true"
      description: Step in real time (false - lockstep, as fast as the loop goes).
  - arg:
      name: record
      default: ""
      description: Folder to record this robot's two nodes into (MCAP); empty records nothing.
  - arg:
      name: duration
      default: "0"
      description: Seconds to run before the nodes exit on their own; 0 runs until stopped.
  - arg:
      name: network
      default: "loopback"
      description: DDS interfaces of both nodes (loopback, all, or addresses).
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      namespace: $(var robot)
      output: screen
      args: "--task $(var task) --seed $(var seed) --dynamics '$(var dynamics)' --record '$(var record)' --network $(var network) --duration $(var duration)"
      param:
        - name: realtime
          value: $(var realtime)
      remap:
        - from: /sim_bridge/observation
          to: /$(var robot)/observation
        - from: /sim_bridge/commands
          to: /$(var robot)/commands
  - node:
      pkg: egtqc_node
      exec: egtqc_node
      name: egtqc_policy
      namespace: $(var robot)
      output: screen
      args: "--task $(var task) --checkpoint $(var checkpoint) --seed $(var seed) --fleet-robot $(var robot) --record '$(var record)' --network $(var network) --duration $(var duration)"
      remap:
        - from: /sim_bridge/observation
          to: /$(var robot)/observation
        - from: /sim_bridge/commands
          to: /$(var robot)/commands
