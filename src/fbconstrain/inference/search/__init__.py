"""The latent search (offline, on the model alone): z_λ and the latent estimates (eq. 15, ``latent.py``),
Algorithm 1 (``bisect.py``), the eq. 5 grid argmax (``argmax.py``), deployment arithmetic (``precision.py``) and
CRL_FB's tightness search (``crl.py``). It never imports the online wing (``inference/calibration``)."""
