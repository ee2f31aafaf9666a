# imutwin: the REST service in a slim Python image, run as a non-root user.
#   docker build -t imutwin .
#   docker run --rm -p 8000:8000 imutwin
# Settings come from IMUTWIN_* variables (docs/api.md), e.g. -e IMUTWIN_MAX_STREAMS=16.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Build context is filtered by .dockerignore: the package sources and their data only.
COPY pyproject.toml README.md ./
COPY sim_core ./sim_core
COPY service ./service
# numba's compiled kernels (docs/adr/0003-compiled-kernels.md): the installed package is not
# writable by the service user, so the cache lives here, compiled at build time (a request
# would otherwise pay ~10 s of compilation) and writable (another CPU recompiles into it).
ENV NUMBA_CACHE_DIR=/var/cache/imutwin-numba
RUN pip install . \
    && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin imutwin \
    && python -c "from sim_core import kernels; kernels.warm()" \
    && chown -R imutwin "$NUMBA_CACHE_DIR"

USER imutwin

# In a container the service listens on every interface (the default, 127.0.0.1, is for
# a developer's machine).
ENV IMUTWIN_HOST=0.0.0.0 \
    IMUTWIN_PORT=8000
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=3s --start-period=10s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/readyz' % os.environ.get('IMUTWIN_PORT', '8000'), timeout=2)"]

CMD ["imutwin", "serve"]
