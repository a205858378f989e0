"""Files a run writes and reads: CSV/NPZ/JSON, USD trajectories, ParaView (VTK) series, plots, renders."""
