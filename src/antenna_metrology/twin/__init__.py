"""The application layer over the chains: the simulated world and what runs across chains.

The chain packages (``psd``, ``fbg``, ``hexapod``, ``encoders``) know nothing of each
other; what combines them lives here: the hexapod closed loop in the twin
(FBG -> iFEM -> strut command, PSD trim), the papers' validation set-ups that read
bundled configurations, and the demo job. Chains never import this package
(``tests/test_architecture.py``).
"""
