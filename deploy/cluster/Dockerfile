# syntax=docker/dockerfile:1
# One image for every fleet process (learner, actors, monitor, router); the command picks the role. From the repo root:
#   docker build -f deploy/cluster/Dockerfile -t tadpo:0.1.0 --build-arg TORCH_INDEX_URL=<a CPU-only torch index> .
#   docker run --rm --network host tadpo:0.1.0 run --students 2
# Layers go from what changes least to what changes most: torch, then the project's dependencies (read from
# pyproject.toml), then the source, so that an edit to the code rebuilds only the last, small layer.
FROM python:3.11-slim

# torch from its own index: PyTorch's CPU-only wheel index (the one whose path ends in /whl/cpu) keeps the image near
# 1 GB on x86_64, where PyPI's wheel pulls CUDA libraries of several GB. Empty: pip's own index. The pin matches the
# Makefile's, so that the project's torch>=2.3 is satisfied and never upgraded by the dependency layer.
ARG TORCH_INDEX_URL=""
ARG TORCH_VERSION=2.13.0
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 OMP_NUM_THREADS=1 MUJOCO_GL=disable \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# a fixed numeric uid: Kubernetes' runAsNonRoot can check a number, not a name (deploy/cluster/k8s.yaml runs as it)
RUN useradd --uid 10001 --user-group --create-home --home-dir /home/tadpo tadpo

WORKDIR /opt/tadpo
RUN if [ -n "${TORCH_INDEX_URL}" ]; then \
        pip install --no-cache-dir --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}"; \
    else \
        pip install --no-cache-dir "torch==${TORCH_VERSION}"; \
    fi

COPY pyproject.toml README.md ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install --no-cache-dir --requirement /tmp/requirements.txt \
    && rm /tmp/requirements.txt

COPY protocol protocol
COPY sim sim
COPY policy policy
COPY actors actors
COPY teacher teacher
COPY learner learner
COPY deploy deploy
COPY benchmarks benchmarks
RUN pip install --no-cache-dir --no-deps .

# runs/ (checkpoints, run records) lands in the working directory unless --checkpoint-dir says otherwise
USER 10001:10001
WORKDIR /home/tadpo
EXPOSE 7447
ENTRYPOINT ["tadpo"]
CMD ["--help"]
