# State of the online learner of egtqc_policy.

std_msgs/Header header

# Entropy-guided discount gamma_H, its momentum v and the temperature loss J(alpha) that drives it.
float64 gamma_h
float64 gamma_velocity
float64 j_alpha

# Entropy temperature and the policy's current entropy estimate (-mean log pi).
float64 alpha
float64 entropy

# Losses of the last update.
float64 critic_loss
float64 actor_loss

# Gradient updates done, transitions stored, and the version of the actor serving actions.
uint64 updates
uint64 buffer_size
uint64 policy_version

# Whether online learning is switched on.
bool learning
