"""Job kinds run by the in-process worker on a real database, checked against the engine run directly."""
