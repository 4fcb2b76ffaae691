"""``kite_leaderboard`` (folder ``leaderboard/``): verifiable submissions and the static site.

:mod:`kite_leaderboard.submission` checks and files submissions (hostile input),
:mod:`kite_leaderboard.site` builds the HTML and Markdown tables, ``kite-leaderboard``
(:mod:`kite_leaderboard.cli`) is the command line.
"""
