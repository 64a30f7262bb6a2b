"""Generation: sampler settings, diffusion schedule, the guided sampler, key easing, seams, edit
dials and blinks, the pipeline."""
