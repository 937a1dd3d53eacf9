"""Shared numerical kernels: body frame, linear subspaces, Gaussians, segmentation, clustering, forest."""
