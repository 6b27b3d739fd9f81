# One image for every fleet process (learner, actors, monitor, router); the command picks the role.
#   docker build -f deploy/cluster/Dockerfile -t tadpo .
#   docker run --rm --network host tadpo run --students 2
# torch goes in first and pinned; to keep the image small on x86_64, point pip at a CPU wheel index through
# PIP_EXTRA_INDEX_URL at build time.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1 MUJOCO_GL=disable
WORKDIR /opt/tadpo
ARG TORCH_SPEC="torch==2.13.0"
RUN pip install --no-cache-dir "${TORCH_SPEC}"
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY sim sim
COPY policy policy
COPY actors actors
COPY teacher teacher
COPY learner learner
COPY deploy deploy
COPY benchmarks benchmarks
RUN pip install --no-cache-dir .
EXPOSE 7447
ENTRYPOINT ["tadpo"]
CMD ["--help"]
