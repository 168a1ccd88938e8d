"""Posed images: datasets (7-Scenes, Cambridge, rosbag2 bags, the synthetic scene), bag reading and writing,
image decoding, pose matching, frame caches and roll augmentation."""
