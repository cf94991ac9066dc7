# Online adaptation: a policy trained on the nominal task serves a robot that differs from it
# (sim_bridge with a dynamics shift) while egtqc_policy keeps learning, both recording.
#   egtqc launch launch_configs/adaptation.launch.yaml \
#       checkpoint:=runs/walker/checkpoint task:=dmc:walker-walk \
#       dynamics:=actuator_gain=0.6 record:=runs/adapt/walker-learn duration:=600
# The control is the same command with learning:=false (transitions are still stored, no
# update runs). Evaluate either session with
#   egtqc bag eval runs/adapt/walker-learn --json --figure runs/adapt/walker-learn.svg
# The simulation runs in real time × real_time_factor, so that the learner's one update per
# transition keeps up; the learner's status (recorded) says how many updates it skipped.
launch:
  - arg:
      name: checkpoint
      description: Checkpoint trained on the nominal task (a run's checkpoint folder). Required.
  - arg:
      name: task
      default: "fetch:reach"
      description: Task to simulate and act in (the checkpoint's).
  - arg:
      name: dynamics
      default: "none"
      description: The shift, KEY=VALUE[,KEY=VALUE…] (actuator_gain, action_delay, mass, friction, obs_noise).
  - arg:
      name: learning
      default: "true"
      description: Keep learning online; false is the control run.
  - arg:
      name: deterministic
      default: "false"
      description: Serve the policy's mean action tanh(μ(s)) instead of a sample (learning still runs on what was served, and adapts less from mean actions alone; serve the saved online checkpoint with it, learning off).
  - arg:
      name: updates_per_step
      default: "1"
      description: Learner updates per stored transition.
  - arg:
      name: recent_fraction
      default: "0.0"
      description: Part of each learner minibatch drawn from the newest recent_window transitions (0 - uniform over the whole buffer).
  - arg:
      name: recent_window
      default: "20000"
      description: How many of the newest transitions recent_fraction draws from.
  - arg:
      name: rollback
      default: "false"
      description: Roll back to the best policy served so far when the current one falls behind it.
  - arg:
      name: rollback_fraction
      default: "0.8"
      description: Roll back when the current moving mean is below this fraction of the best's.
  - arg:
      name: rollback_window
      default: "10"
      description: Episodes in each moving mean of the rollback guard.
  - arg:
      name: sync_interval
      default: "50"
      description: Updates between two publications of the learner's weights to the serving core (the policy that acts is at most this many updates old; 1 made the heavier walker adapt better, BENCHMARKS.md).
  - arg:
      name: learner_threads
      default: "1"
      description: Threads of the online learner's matrix products.
  - arg:
      name: intervention_timeout
      default: "0.5"
      description: Seconds each message on /egtqc_policy/intervention (a human's action, task units) replaces the policy's command.
  - arg:
      name: real_time_factor
      default: "1.0"
      description: Simulated seconds per wall-clock second.
  - arg:
      name: seed
      default: "0"
      description: Seed of the simulator's resets and of the policy's sampling and minibatches.
  - arg:
      name: record
      default: ""
      description: Folder to record both nodes into (MCAP); empty records nothing.
  - arg:
      name: duration
      default: "0"
      description: Seconds to run before both nodes exit on their own; 0 runs until stopped.
  - arg:
      name: save_directory
      default: ""
      description: Where the online checkpoint is saved on exit; empty saves it next to the checkpoint.
  - node:
      pkg: sim_bridge
      exec: sim_bridge
      name: sim_bridge
      output: screen
      args: "--task $(var task) --seed $(var seed) --dynamics '$(var dynamics)' --record '$(var record)' --duration $(var duration)"
      param:
        - name: realtime
          value: true
        - name: real_time_factor
          value: $(var real_time_factor)
  - node:
      pkg: egtqc_node
      exec: egtqc_node
      name: egtqc_policy
      output: screen
      args: "--task $(var task) --checkpoint $(var checkpoint) --seed $(var seed) --learner-threads $(var learner_threads) --sync-interval $(var sync_interval) --record '$(var record)' --duration $(var duration)"
      param:
        - name: learning
          value: $(var learning)
        - name: deterministic
          value: $(var deterministic)
        - name: updates_per_step
          value: $(var updates_per_step)
        - name: recent_fraction
          value: $(var recent_fraction)
        - name: recent_window
          value: $(var recent_window)
        - name: rollback
          value: $(var rollback)
        - name: rollback_fraction
          value: $(var rollback_fraction)
        - name: rollback_window
          value: $(var rollback_window)
        - name: save_directory
          value: "$(var save_directory)"
        - name: intervention_timeout
          value: $(var intervention_timeout)
