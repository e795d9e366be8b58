"""quad_bringup: the integration layer: the `quad` CLI, the orchestrator (process wiring
instead of launch files), child processes, ROS domains, the witness node and the benches."""
