"""Live monitoring service (a thin layer over the chains). Arrives with its issue."""
