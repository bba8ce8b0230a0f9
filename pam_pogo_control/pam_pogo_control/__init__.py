"""pam_pogo_control."""
