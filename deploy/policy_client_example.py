"""Ask a `tadpo serve` for an action, with zenoh and msgpack only (no tadpo import): what a vehicle computer runs.

    python deploy/policy_client_example.py tcp/127.0.0.1:7448 obs.npz [RUN]   # obs.npz: one observation's fields

Arrays travel as maps {"dtype", "shape", "data"} (C order, little-endian) inside a msgpack map {"v": 1, "kind": ...}.
"""

import json
import sys

import msgpack
import numpy as np
import zenoh


def act(session, obs, run="default", timeout=1.0):
    req = {"v": 1, "kind": "act",
           "obs": {k: {"dtype": str(a.dtype), "shape": list(a.shape), "data": a.tobytes()} for k, a in obs.items()}}
    for reply in session.get(f"tadpo/{run}/policy/act", payload=msgpack.packb(req), timeout=timeout):
        if reply.err is not None:
            raise RuntimeError(reply.err.payload.to_string())
        msg = msgpack.unpackb(reply.ok.payload.to_bytes())
        a = msg["action"]
        return np.frombuffer(a["data"], a["dtype"]).reshape(a["shape"]), msg["version"]
    raise TimeoutError("no reply: is `tadpo serve` running and reachable?")


if __name__ == "__main__":
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')  # open returns once connected (a peer would connect in the background)
    conf.insert_json5("connect/endpoints", f'["{sys.argv[1]}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as s:
        obs = dict(np.load(sys.argv[2]))
        action, version = act(s, obs, run=sys.argv[3] if len(sys.argv) > 3 else "default")
        print(json.dumps({"action": action.tolist(), "version": version}))
