"""A run: its folder and the names of its files, its config, its weights and checkpoint, the
trunk's cached outputs on every frame, and starting or resuming work in a folder.

Training writes a run; belief tree search, evaluation, the robot API, the ROS node and the
report read one, all through this layer. Reading a run's config, summary and metrics
(`daor.run.directory`) imports no torch.
"""
