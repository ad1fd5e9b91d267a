"""The simulator: arena configuration and presets (Table I), type encodings, the Warp-stepped ArenaBatch."""
