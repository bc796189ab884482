"""The numerical core: hex grid, transition maps, entropy metrics, FootSLAM, alignment, Turbo FeetSLAM.

Imports nothing from the web or database layers; usable as a library and from the CLI.
"""
