"""Models: the audio encoders, the 1-D U-Net, the talking-head model, its card and checkpoints."""
