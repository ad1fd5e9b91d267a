"""warp-het: heterogeneous robots, one shared policy, Warp arenas, PPO and curriculum learning."""

from warp_het.sim.config import ENCODINGS, MODES, ArenaConfig

__all__ = ["ArenaConfig", "ArenaBatch", "ENCODINGS", "MODES"]


def __getattr__(name):
    # ArenaBatch imports warp; keep `import warp_het` light for the learner side.
    if name == "ArenaBatch":
        from warp_het.sim.arena import ArenaBatch

        return ArenaBatch
    raise AttributeError(name)
