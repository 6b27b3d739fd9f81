"""The cluster files of deploy/cluster/ beyond what their linters see (`make lint` runs kubernetes-validate,
shellcheck and hadolint, then this file): every command line in the manifests parses with this CLI, threads follow
the CPU requests, the image is pinned; the Slurm script, run with stand-ins for srun / scontrol / scancel / tadpo,
waits for the learner, derives seeds from the job, and checkpoints and requeues at the time limit."""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import time
import tomllib
from pathlib import Path

import pytest
from fleet_utils import ROOT, free_port

from deploy.cli import build_parser

CLUSTER = ROOT / "deploy" / "cluster"


# --- Kubernetes ---------------------------------------------------------------------------------------------------

def manifests() -> dict[str, dict]:
    yaml = pytest.importorskip("yaml", reason="PyYAML comes with the lint extra (`make lint`)")
    return {f"{d['kind']}/{d['metadata']['name']}": d for d in yaml.safe_load_all((CLUSTER / "k8s.yaml").read_text())}


def containers() -> list[tuple[dict, dict]]:
    return [(d["spec"]["template"]["spec"], c) for d in manifests().values() if d["kind"] == "Deployment"
            for c in d["spec"]["template"]["spec"]["containers"]]


def container_env(c: dict) -> dict[str, str]:
    env = dict(manifests()["ConfigMap/tadpo-fleet"]["data"], POD_NAME="tadpo-students-5d9f-x2x7q", OMP_NUM_THREADS="2")
    return env | {e["name"]: e["value"] for e in c.get("env", []) if "value" in e}


def tadpo_argv(c: dict) -> list[str]:
    """The container's tadpo arguments as the process gets them: $(VAR) expanded by Kubernetes, or $VAR by sh."""
    env = container_env(c)
    if c.get("command", [])[:2] == ["sh", "-c"]:
        line = c["args"][0].split("exec tadpo", 1)[1]
        return shlex.split(re.sub(r"\$(\w+)", lambda m: (env | {"R": "--resume"})[m.group(1)], line))
    return [re.sub(r"\$\((\w+)\)", lambda m: env[m.group(1)], a) for a in c["args"]]


def test_every_command_line_in_the_manifests_parses(monkeypatch):
    for k, v in manifests()["ConfigMap/tadpo-fleet"]["data"].items():
        monkeypatch.setenv(k, v)
    for _, c in containers():
        args = build_parser().parse_args(tadpo_argv(c))
        assert args.run == "k8s" and args.tls_ca == "/etc/tadpo/tls/ca.crt", c["name"]
        assert args.heartbeat == "/tmp/tadpo/heartbeat", c["name"]
        for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
            cmd = c[probe]["exec"]["command"]
            assert cmd[0] == "tadpo" and build_parser().parse_args(cmd[1:]).heartbeat == args.heartbeat
            assert c[probe]["timeoutSeconds"] >= 5  # the default 1 s is less than a loaded node's Python start


def test_threads_follow_the_cpu_request_and_the_image_is_pinned():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    for _, c in containers():
        threads = next(e for e in c["env"] if e["name"] == "OMP_NUM_THREADS")["valueFrom"]["resourceFieldRef"]
        assert threads["resource"] == "requests.cpu" and threads["containerName"] == c["name"]
        assert c["image"] == f"tadpo:{version}" and c["imagePullPolicy"] == "IfNotPresent"
        assert {"cpu", "memory"} <= set(c["resources"]["requests"]) and "memory" in c["resources"]["limits"]
    learner = manifests()["Deployment/tadpo-learner"]["spec"]["template"]["spec"]
    assert learner["terminationGracePeriodSeconds"] >= 120  # the final checkpoint
    assert '--torch-threads "$OMP_NUM_THREADS"' in learner["containers"][0]["args"][0]


def test_the_tls_paths_lie_in_the_secret_s_mount_and_the_zenoh_options_load():
    import zenoh

    data = manifests()["ConfigMap/tadpo-fleet"]["data"]
    for spec, c in containers():
        mounts = {m["name"]: m["mountPath"] for m in c["volumeMounts"]}
        volumes = {v["name"]: v for v in spec["volumes"]}
        assert volumes["tls"]["secret"]["secretName"] == "tadpo-tls"
        for var in ("TADPO_TLS_CA", "TADPO_TLS_CERT", "TADPO_TLS_KEY"):
            assert data[var].startswith(mounts["tls"] + "/")
    cfg = zenoh.Config.from_json5(manifests()["ConfigMap/tadpo-zenoh"]["data"]["zenoh.json5"])
    assert cfg.get_json("transport/link/tls/verify_name_on_connect") == "false"


def test_the_zenoh_option_lets_the_fleet_certificate_reach_an_address_it_does_not_name(tmp_path, monkeypatch):
    """As a gossip link to a pod IP: the certificate names tadpo-learner only. Mutual TLS still needs the CA."""
    from benchmarks.certs import have_openssl, make_ca, make_cert
    from deploy.cli import main
    from protocol.member import FleetMember
    from protocol.session import SessionConfig

    if not have_openssl():
        pytest.skip("no openssl command to make test certificates")
    option = tmp_path / "zenoh.json5"
    option.write_text(manifests()["ConfigMap/tadpo-zenoh"]["data"]["zenoh.json5"])
    ca, other_ca = make_ca(tmp_path, "ca"), make_ca(tmp_path, "other")
    cert, key = make_cert(tmp_path, ca, "fleet", ips=(), dns=("tadpo-learner",))  # as DEPLOY.md makes it
    stranger, stranger_key = make_cert(tmp_path, other_ca, "stranger", ips=(), dns=("tadpo-learner",))
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    learner = SessionConfig(listen=[ep], tls_ca=str(ca[0]), tls_cert=str(cert), tls_key=str(key),
                            config_file=str(option))
    for k, v in {"TADPO_ENDPOINT": ep, "TADPO_RUN": "k8s", "TADPO_TLS_CA": str(ca[0])}.items():
        monkeypatch.setenv(k, v)
    with FleetMember(learner, "k8s", "learner", "0"):
        mtls = ["--tls-cert", str(cert), "--tls-key", str(key)]
        assert main(["health", "--learner", "--wait", "10", *mtls, "--zenoh-config", str(option)]) == 0
        assert main(["health", "--learner", "--wait", "2", *mtls]) == 1  # the name check refuses 127.0.0.1
        assert main(["health", "--learner", "--wait", "2", "--tls-cert", str(stranger), "--tls-key",
                     str(stranger_key), "--zenoh-config", str(option)]) == 1


# --- Dockerfile ---------------------------------------------------------------------------------------------------

def test_the_dockerfile_installs_dependencies_before_the_source_and_runs_as_a_user():
    lines = (CLUSTER / "Dockerfile").read_text().splitlines()

    def first(prefix: str) -> int:
        return next(i for i, line in enumerate(lines) if line.strip().startswith(prefix))

    assert first("ARG TORCH_INDEX_URL") < first("RUN if [ -n \"${TORCH_INDEX_URL}\" ]")
    assert first("COPY pyproject.toml") < first("COPY protocol")
    assert any("--requirement" in line for line in lines[first("COPY pyproject.toml"):first("COPY protocol")])
    assert re.fullmatch(r"USER [1-9]\d*:[1-9]\d*", lines[first("USER")].strip())  # numeric: runAsNonRoot checks it
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".git", ".venv", "runs"} <= set(ignored)


# --- Slurm ---------------------------------------------------------------------------------------------------------

FAKES = {
    # each stand-in appends what it was asked to $LOG; the learner runs until a scancel (or FAKE_LEARNER_S)
    "scontrol": 'if [ "$1" = show ]; then printf "node1\\nnode2\\n"; else echo "scontrol $*" >> "$LOG"; fi',
    # slow on purpose: the learner exits while the script's trap still runs, a race the script must survive
    "scancel": 'echo "scancel $*" >> "$LOG"; touch "$STOP"; sleep 0.5',
    "hostname": 'echo "node$((SLURM_NODEID + 1))"',
    "srun": 'echo "srun $*" >> "$LOG"\n'
            'while [ "$1" != tadpo ] && [ "$1" != bash ]; do shift; done\n'
            'if [ "$1" = bash ]; then for n in 0 1; do SLURM_NODEID=$n "$@"; done; else exec "$@"; fi',
    "tadpo": 'echo "tadpo $* | $TADPO_RUN $TADPO_ENDPOINT threads=$OMP_NUM_THREADS" >> "$LOG"\n'
             'if [ "$1" = learner ]; then\n'
             '  for _ in $(seq "${FAKE_LEARNER_S:-300}0"); do [ -e "$STOP" ] && break; sleep 0.1; done\n'
             'fi',
}


def run_sbatch(tmp_path: Path, *, restarts: int = 0, learner_s: float | None = None,
               time_limit: bool = False) -> tuple[int, list[str]]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name, body in FAKES.items():
        (bin_dir / name).write_text("#!/usr/bin/env bash\n" + body + "\n")
        (bin_dir / name).chmod(0o755)
    log = tmp_path / "log"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TADPO_", "SLURM_"))}
    env |= {"PATH": f"{bin_dir}:{env['PATH']}", "LOG": str(log), "STOP": str(tmp_path / "stop"),
            "SLURM_JOB_ID": "4242", "SLURM_JOB_NODELIST": "node[1-2]", "SLURM_CPUS_PER_TASK": "8",
            "SLURM_NODEID": "0", "SLURM_RESTART_COUNT": str(restarts)}
    if learner_s is not None:
        env["FAKE_LEARNER_S"] = str(learner_s)
    proc = subprocess.Popen(["bash", str(CLUSTER / "fleet.sbatch")], cwd=tmp_path, env=env)
    if time_limit:  # Slurm's --signal=B:USR1@300, once the actors are up
        deadline = time.monotonic() + 30
        while "tadpo actor" not in (log.read_text() if log.exists() else "") and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGUSR1)
    rc = proc.wait(60)
    return rc, log.read_text().splitlines()


def argv_of(lines: list[str], command: str) -> list[list[str]]:
    return [line.split(" | ")[0].split()[2:] for line in lines if line.startswith(f"tadpo {command}")]


def test_slurm_waits_for_the_learner_and_derives_seeds_from_the_job(tmp_path):
    rc, lines = run_sbatch(tmp_path, learner_s=1.0)
    assert rc == 0
    assert [line for line in lines if line.startswith("srun")] and all(
        "--overlap" in line for line in lines if line.startswith("srun"))
    first_actor = next(i for i, line in enumerate(lines) if line.startswith("tadpo actor"))
    assert any(line.startswith("tadpo health --learner") for line in lines[:first_actor])  # no sleep: a check
    (learner,) = argv_of(lines, "learner")
    assert "--resume" not in learner and learner[learner.index("--listen") + 1] == "tcp/0.0.0.0:7447"
    assert learner[learner.index("--seed") + 1] == "424200000" and learner[learner.index("--torch-threads") + 1] == "2"
    actors = [line for line in lines if line.startswith("tadpo actor")]
    assert len(actors) == 2 * (4 + 2) and all("| slurm-4242 tcp/node1:7447 threads=1" in a for a in actors)
    seeds = [a[a.index("--seed") + 1] for a in argv_of(lines, "actor")]
    assert len(set(seeds)) == len(seeds) and "424200101" in seeds  # node 2's second student
    assert "scontrol requeue 4242" not in lines  # a learner that ended by itself: the run is over


def test_slurm_checkpoints_and_requeues_at_the_time_limit(tmp_path):
    (tmp_path / "runs" / "slurm-4242").mkdir(parents=True)
    (tmp_path / "runs" / "slurm-4242" / "latest.pt").write_bytes(b"")
    rc, lines = run_sbatch(tmp_path, restarts=1, time_limit=True)
    assert rc == 0
    (learner,) = argv_of(lines, "learner")
    assert "--resume" in learner and learner[learner.index("--seed") + 1] == "424210000"  # a requeue: new seeds
    stop = lines.index("scancel --signal=TERM 4242")  # every step's tasks: the learner's final checkpoint
    assert lines[-1] == "scontrol requeue 4242" and stop < len(lines) - 1
