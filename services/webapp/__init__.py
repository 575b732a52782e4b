"""The web app (`eventkg serve web`): a page over the running kg_api and planner, through their Python
clients over HTTP, and over the files `eventkg eval nav --episodes / --trajectories` and `eventkg eval
plan --plans` write (docs/web.md)."""
