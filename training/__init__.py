"""Training and evaluation scripts of safemerge (run as `python -m training.<module>`)."""
