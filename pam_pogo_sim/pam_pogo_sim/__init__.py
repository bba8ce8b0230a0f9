"""pam_pogo_sim."""
