"""Image-to-LiDAR pretraining (`superflow-train pretrain`)."""
