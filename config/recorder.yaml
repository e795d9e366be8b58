# quad_recorder: records every /quad/* topic and /clock into a rosbag2 bag with MCAP storage
# (quad_bag/recorder_node.py reads this file; every key is also a ROS parameter of
# `python -m quad_bag.recorder_node`). Units in the key names.

bag_dir: ""                    # "" -> bags/quad_<YYYYmmdd-HHMMSS> under the working directory
topics_regex: "^/quad/|^/clock$"   # topics to record (Python re.search on the full name)
compression: zstd              # MCAP chunk compression: none | lz4 | zstd
chunk_size_bytes: 262144       # a chunk is closed when it reaches this size ...
flush_period_s: 0.5            # ... or after this much wall time: a crash loses at most this
summary_period_s: 0.25         # wall period of the recorder_summary.json rewrite
discovery_period_s: 0.25       # wall period of the graph scan for new topics and publishers
queue_depth: 10000             # subscription depth (KEEP_LAST): backlog tolerated before loss
max_batch: 2000                # messages taken from the queues per executor wake-up
tf_from_state: true            # also write /tf (world -> base_link) from each state (and publish it where tf2_msgs exists)
