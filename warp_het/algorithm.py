"""Former import path of PPOConfig and Algorithm, kept for users' code: the module is `warp_het.rl.algorithm`."""

import sys

import warp_het.rl.algorithm as _module

sys.modules[__name__] = _module
