"""Numerical kernels shared by several fillers: body frame, linear subspaces, Gaussians, gaps, continuity,
placements, rigid motion, take PCA, segmentation, clustering, forest."""
