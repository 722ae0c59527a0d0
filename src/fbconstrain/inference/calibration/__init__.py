"""Online calibration (real episodes): Algorithm 2 (``calibrate.py``, its η′ rules in ``threshold_rules.py``,
per-λ pooling and the selection in ``pooling.py``), Algorithm 3 (``hoeffding.py``), two-policy mixing
(``mixing.py``) and what they share (``online.py``). It reaches the model only through the callables it is
given (deploy, bisect, latent), never the latent-search wing (``inference/search``)."""
