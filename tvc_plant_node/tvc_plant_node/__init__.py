"""The simulated TVC plant node."""
