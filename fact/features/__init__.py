"""The per-pair features of the paper: co-visibility, sampling, neighbourhoods, entropies, Sinkhorn."""


def compile_kernels() -> None:
    """Compile the features' numba kernels (both Sinkhorn precisions, FPS) into numba's on-disk cache, so that
    the first pair scored does not wait for them (~10 s once per install)."""
    import numpy as np

    from fact.features.sampling import farthest_point_sampling
    from fact.features.sinkhorn import sinkhorn_divergences

    x = np.random.default_rng(0).normal(size=(8, 3))
    for dtype in (np.float32, np.float64):
        sinkhorn_divergences(x, [4, 4], x, [4, 4], dtype=dtype)
    farthest_point_sampling(x, 4)
