"""The oisac command line."""
