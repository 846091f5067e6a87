"""`apogen bench`: the generated C timed against what a user would pick instead."""
