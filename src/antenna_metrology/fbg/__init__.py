"""Contact chain: FBG strain sensors and inverse-FEM shape sensing of the legs
(Zhao et al. 2019, ``shared/seeds/001_*``). Arrives with its issue."""
