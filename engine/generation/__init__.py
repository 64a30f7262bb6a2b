"""Generation: the sampler settings, diffusion schedule, guided in-painting sampler, seams, the pipeline."""
