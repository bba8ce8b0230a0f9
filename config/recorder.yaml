# Session recorder (pam_pogo_control recorder): one rosbag2 MCAP bag per session.
recorder:
  ros__parameters:
    output_root: sessions            # bags go to <output_root>/<subject>_<date>_<time> when
                                     # /recorder/start gives no output_dir
    # topics: [/pam/cylinder_states, /pam/footswitches]   # record only these (unset: every topic)
    # exclude_topics: [/rosout]                            # never record these
    discovery_period_s: 0.5          # how often new topics (and nodes' parameters) are looked for
    drain_period_s: 0.02             # samples are taken from the queues every 20 ms, not one by one
    split_duration_s: 60.0           # new <bag>_<i>.mcap every minute of recorded time; 0: one file
    flush_period_s: 1.0              # recorded data reaches the OS at least every second, so a
                                     # killed recorder loses at most about that (pam-pogo recover)
    queue_depth: 2000                # subscription depth: 4 s of a 500 Hz stream while busy
    compression: none                # MCAP chunk compression: none (rosbag2's default), zstd, lz4
    query_parameters: true           # store every node's parameters in the bag's custom_data
    record_on_activate: false        # start a session when the node becomes active (with `subject`)
    subject: ''
    source_dir: ''                   # tree whose `git describe --always --dirty` is stored
