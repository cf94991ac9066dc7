# One event of experience the policy node handed its online learner, in the order it did:
# the write-ahead log of online learning. A node started with `resume` stores the ones its
# autosave does not hold yet, so a killed node loses none of what it had handed over.

# Position in the online session's stream of learner events (1, 2, ...; transitions and gaps
# alike), counted over every process of the session.
uint64 sequence
# The robot that produced it: its fleet id (empty for a node that learns alone).
string robot
# The robot's episode and the step in it that the event closes, counted by the edge that sent
# it from the start of its session (a gap opens the next episode).
uint32 episode
uint32 step
# The stream broke the episode in progress here (no transition below).
bool gap
# The transition was added to the input statistics (normalization was not frozen).
bool observed

# The transition, in learner units (actions in [-1, 1]).
float32[] observation
float32[] action
float32 reward
float32[] next_observation
bool terminated
bool truncated
# Goal tasks only (empty otherwise): the goal achieved before the step, the desired goal,
# the goal achieved after it.
float32[] achieved_goal
float32[] desired_goal
float32[] next_achieved_goal
