"""The per-pair features of the paper: co-visibility, sampling, neighbourhoods, entropies, Sinkhorn."""
