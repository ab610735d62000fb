"""The object vocabulary that instructions are matched against (phrases.py); the subsets live in oe_data/subsets."""
