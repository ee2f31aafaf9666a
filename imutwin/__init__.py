"""imutwin's client side: :mod:`imutwin.client`, a Python client of the service.

The service itself is :mod:`service` and the simulator :mod:`sim_core`; this package imports
neither, so it can be split out into a package of its own.
"""
