"""Measurements of results: the bed's surface angle, drum regimes, segregation, bed stability."""
