"""Fitting: the one training loop and its roles (surrogate, encoder, direct-learning), ensembles,
multi-candidate encoders, pessimistic and conservative surrogates, per-goal optimization."""
