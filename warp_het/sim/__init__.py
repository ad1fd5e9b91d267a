"""The simulator: arena configuration and presets (Table I), type encodings, the Warp data model and the Warp-stepped ArenaBatch."""
