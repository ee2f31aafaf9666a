"""imutwin's HTTP service: scenario documents in, sample batches out (FastAPI).

Nothing happens at import: build the application with :func:`service.app.create_app`.
"""
