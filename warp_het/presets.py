"""Former import path of the Table I presets, kept for users' code: the module is `warp_het.sim.presets`."""

import sys

import warp_het.sim.presets as _module

sys.modules[__name__] = _module
