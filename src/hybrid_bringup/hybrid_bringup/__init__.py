"""Scenarios, the headless and graph runners, the recorder; installs config/ as share data."""
