"""Stewart-platform compensation of the subreflector (Zhao et al. 2019,
Appendix A). Arrives with its issue."""
