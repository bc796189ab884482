"""FeetSLAM: open collaborative indoor mapping built on FootSLAM."""
