"""Dataset sources: each a plug-in package (calvin/, lerobot/) found through registry.py, read through protocol.py."""
