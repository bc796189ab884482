"""End to end: real servers, processes and browsers (marked ``system``; scripts/test.sh runs them)."""
