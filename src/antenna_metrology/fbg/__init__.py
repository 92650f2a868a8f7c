"""Contact chain: FBG strain sensors and inverse-FEM shape sensing of the legs.

Zhao et al. 2019 (``shared/seeds/001_*``; docs/fbg.md): wavelength to strain
(``sensors``), inverse frame elements (``ifem``), surface-to-section strain maps
and the legs (``model``), the platform solve (``solve``), placement
(``placement``), the PyNite forward model (``forward``, needs the ``fem``
extra), the twin's readings (``simulate``) and the validation (``validation``).
"""
