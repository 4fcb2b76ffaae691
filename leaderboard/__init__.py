"""``kite_leaderboard`` (folder ``leaderboard/``): result-submission format and checks.

Empty until the leaderboard issue lands.
"""
