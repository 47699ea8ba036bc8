# A robot's semantic perception vector h_o for one control tick. Neighbours within the
# interaction radius D_I read it for the interaction (GAT) step of the same tick.
#
# Frame: header.frame_id "arena" (REP 103), metres. The factors are dimensionless network
# activations.

std_msgs/Header header             # stamp: when h_o was computed
uint32 sender_id                   # robot index of the sender
uint8 role                         # RobotState.ROLE_* of the sender; only same-role robots interact
uint64 tick                        # the control tick this vector answers (RobotStateArray.tick)
geometry_msgs/Point sender_position # sender's position used for the D_I test, m
float32[] h_o                      # semantic perception vector, length = the network's hidden size
float32[] z_disentangled           # Z_d as used when acting (K factors, the beta-VAE mean)
float32[] z_disentangled_logvar    # log sigma^2 of the Z_d posterior (K), for inspection
float32[] z_mixture                # Z_m, the mixture factors (K); empty for networks without them
uint8 round                        # interaction round this vector feeds: 0 for h_o; TRANSFER
                                   # sends its hidden state again for rounds 1 and 2
