"""Former module of the env runners, kept until every import names `warp_het.rl.runners`."""

import sys

import warp_het.rl.runners as _module

sys.modules[__name__] = _module
