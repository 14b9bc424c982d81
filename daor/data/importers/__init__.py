"""What makes a store from recorded data: COIL-100 (`coil100`, with its occlusion protocol's
`image_occluder`), GERMS as frames or as the authors' beliefs (`germs_frames`,
`germs_beliefs`, sharing `germs`), a folder of images with a CSV (`folder`), and ROS bags
(`rosbag`)."""
