"""pam_pogo_safety."""
