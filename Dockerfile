# ILPO Studio: the service (`ilpo serve`) with local worker processes.
#   docker build -t ilpo-studio .                       (add --build-arg EXTRAS=ray for Ray)
#   docker run -p 8000:8000 -v ilpo-data:/data -e ILPO_STUDIO_TOKEN=change-me ilpo-studio
# The service listens on 0.0.0.0 inside the container: it refuses to start without
# ILPO_STUDIO_TOKEN (or ILPO_STUDIO_INSECURE_NO_TOKEN=1), so that only token holders can start
# or delete runs. Reached by another name than localhost? List it: ILPO_STUDIO_ALLOWED_HOSTS.

# ---- build: compilers for box2d-py (gymnasium[box2d]) and ilpo.native's loops stay in this stage
FROM python:3.11-slim AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential swig \
 && rm -rf /var/lib/apt/lists/*
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
# torch first, from the CPU index, so the project's torch requirement is already satisfied and
# pip never pulls a CUDA build.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
WORKDIR /src
COPY pyproject.toml README.md ./
COPY ilpo ./ilpo
COPY app ./app
COPY static ./static
ARG EXTRAS=""
RUN pip install ".[service,experts${EXTRAS:+,$EXTRAS}]"
# ilpo.native's loops, every variant of this architecture (the runtime picks by its CPU's
# flags), into the installed package's prebuilt/: the runtime stage has no compiler.
RUN python -m ilpo.native build

# ---- runtime
FROM python:3.11-slim
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin ilpo \
 && mkdir -p /data \
 && chown ilpo:ilpo /data
COPY --from=build /opt/venv /opt/venv
# The dashboard comes with the package, under /opt/venv/share/ilpo-studio/static.
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    ILPO_DATA_DIR=/data
USER ilpo
WORKDIR /home/ilpo
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status != 200)"]
CMD ["ilpo", "serve", "--host", "0.0.0.0", "--port", "8000"]
