"""Studies: the resumable study engine, statistics, and the paper's studies (cells, reports, claims)."""
