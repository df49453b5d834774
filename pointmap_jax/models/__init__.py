"""pi0 / pi0.5 in pure JAX (Flax NNX): SigLIP, multi-expert Gemma, flow matching, openpi checkpoint I/O."""
