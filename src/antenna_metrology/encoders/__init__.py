"""Elevation-mechanism errors from four encoders (Xu et al. 2023,
``shared/seeds/003_*``). Arrives with its issue."""
