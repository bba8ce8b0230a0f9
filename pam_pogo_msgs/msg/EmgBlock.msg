# A block of multichannel surface EMG (the paper's 1 kHz recording, section III), volts at the
# electrode. The simulated plant publishes one block per 2 ms step (two samples per channel);
# a DAQ driver on a rig publishes the same topic with its own block length.
std_msgs/Header header        # stamp: time of the block's first sample
uint64 step                   # plant step the block starts at (sim); a DAQ's block counter
float64 sample_rate_hz        # samples per second per channel
string[] channel_names        # e.g. right_SL ... left_RF (pam_pogo_core.emg.CHANNELS)
uint32 samples_per_channel    # samples of each channel in this block
float64[] data                # sample-major: data[i * n_channels + c], i = 0..samples-1 [V]
