# One control step of a task, as the simulator (or a robot driver) saw it.
# A transition for learning is (previous observation, applied_action, this reward, this observation).

std_msgs/Header header

# Flat task observation, in the order of the task's Rust port.
float64[] observation
# Goal-conditioned tasks only (empty otherwise).
float64[] achieved_goal
float64[] desired_goal

# The action that was applied on the step that produced this observation
# (empty on the first observation of an episode).
float64[] applied_action

# Reward of the step that produced this observation (0 on the first observation).
float64 reward
# The task reached a terminal state (bootstrapping stops).
bool terminated
# The episode was cut by its time limit (bootstrapping continues).
bool truncated

# Episode counter since the simulator started, and step index within it (0 = after reset).
uint32 episode
uint32 step
