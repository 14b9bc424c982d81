"""The track store: its file (`tracks`), its identity (`fingerprint`), what it holds in the
shape of the paper's Table 1 (`summary`), images as the network sees them (`images`), and the
splits a run draws from it (`validation` tracks, `folds`)."""
