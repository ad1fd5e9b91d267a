"""Former import path of ArenaBatch, kept for users' code: the module is `warp_het.sim.arena`."""

import sys

import warp_het.sim.arena as _module

sys.modules[__name__] = _module
