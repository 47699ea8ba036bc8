# Progress and result of the running episode, computed with the shared task logic.

std_msgs/Header header       # stamp: time of the step this status describes
string task                  # "food" or "wolves"
uint32 episode               # counts from 1
uint32 step                  # environment steps taken in this episode (0 right after reset)
bool done                    # true on the last status of an episode
bool success                 # task solved (every food matched / every sheep caught)
float32 step_reward          # mean reward of the learners over this step
float64 episode_reward       # sum over the episode so far of step_reward
uint32 captures              # sheep caught so far (wolves task; 0 for food)
uint32 agents_alive          # learners still in play
