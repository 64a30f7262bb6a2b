"""Denoising networks: one fully convolutional 1-D U-Net, configured as face and head models."""
