"""Pure Warp kernels of the arena simulator; this package imports only warp."""
