"""imutwin's stateless numerical core: motion, ideal signals, error model, noise, chip chain.

No web code lives here: sim_core imports only the standard library, numpy and scipy.
"""

MODEL_VERSION = "0.1.0"
