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

# Safety while learning (parameters rollback, rollback_fraction, rollback_window). An episode's
# score is its success (1 or 0) on goal tasks and its return otherwise. current_mean is the mean
# score of the last rollback_window episodes, window_episodes how many of them have been scored
# (current_mean is 0 until then); best_mean is the best such mean so far, reached while the
# policy best_policy_version was serving (0: no full window yet); rollbacks counts returns to it;
# episodes counts every scored episode.
uint64 rollbacks
uint64 best_policy_version
float64 best_mean
float64 current_mean
uint64 window_episodes
uint64 episodes

# Times learning was paused (learning set to false); the learning field is the state now.
uint64 pauses

# Whether the learner keeps up: updates owed now, updates owed beyond the backlog cap and never
# run, transitions dropped because its queue was full, and the updates run per stored transition
# over the last second (with adaptive_updates, the extra ones included).
uint64 update_backlog
uint64 skipped_updates
uint64 dropped_transitions
float64 updates_per_step_effective

# A human's take-over through ~/intervention: control steps commanded with a human's action so
# far, and whether one is taking over now.
uint64 interventions
bool intervening
