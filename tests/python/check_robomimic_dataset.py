"""Reads a ds4d dataset the way robomimic does and prints what it found as JSON.

Mirrors robomimic's loaders (utils/file_utils.py get_env_metadata_from_dataset and
get_shape_metadata_from_dataset, utils/dataset.py SequenceDataset): env_args via json.loads,
demos sorted by their integer, num_samples per demo, obs/<key> per configured key, 2-D actions
in [-1, 1], masks decoded from byte strings. Exits non-zero on the first violation.
"""
import json
import sys

import h5py
import numpy as np


def fail(message):
    print(json.dumps({"ok": False, "error": message}))
    sys.exit(1)


def main(path, low_dim_keys, image_keys):
    out = {"ok": True}
    with h5py.File(path, "r") as f:
        env_args_raw = f["data"].attrs["env_args"]
        if not isinstance(env_args_raw, str):
            fail(f"env_args reads as {type(env_args_raw).__name__}, robomimic needs str")
        env_meta = json.loads(env_args_raw)
        for key in ("env_name", "type", "env_kwargs"):
            if key not in env_meta:
                fail(f"env_args lacks {key}")
        out["env_name"] = env_meta["env_name"]
        out["format_version"] = f["data"].attrs["ds4d_format_version"]
        demos = list(f["data"].keys())
        inds = np.argsort([int(elem[5:]) for elem in demos])
        demos = [demos[i] for i in inds]
        out["demos"] = demos
        total = 0
        for ep in demos:
            g = f[f"data/{ep}"]
            n = int(g.attrs["num_samples"])
            total += n
            actions = g["actions"][()]
            if actions.ndim != 2 or actions.shape != (n, 7) or actions.dtype != np.float64:
                fail(f"{ep}/actions: shape {actions.shape} dtype {actions.dtype}")
            if np.abs(actions).max() > 1.0:
                fail(f"{ep}/actions outside [-1, 1]")
            for name in ("actions_abs", "states"):
                if g[name].shape[0] != n or g[name].ndim != 2:
                    fail(f"{ep}/{name}: shape {g[name].shape}")
            if g["rewards"].shape != (n,) or g["dones"].shape != (n,):
                fail(f"{ep}: rewards/dones shapes {g['rewards'].shape} {g['dones'].shape}")
            if g["rewards"].dtype.kind != "f" or g["dones"].dtype.kind not in "iub":
                fail(f"{ep}: rewards/dones dtypes {g['rewards'].dtype} {g['dones'].dtype}")
            if g["states"].dtype != np.float64 or g["actions_abs"].shape[1] != 7:
                fail(f"{ep}: states dtype {g['states'].dtype}, actions_abs {g['actions_abs'].shape}")
            if not isinstance(g.attrs["num_samples"], (int, np.integer)):
                fail(f"{ep}: num_samples is {type(g.attrs['num_samples']).__name__}")
            for group in ("obs", "next_obs"):
                for k in low_dim_keys:
                    d = g[f"{group}/{k}"]
                    if d.shape[0] != n or d.ndim != 2 or d.dtype != np.float64:
                        fail(f"{ep}/{group}/{k}: shape {d.shape} dtype {d.dtype}")
                for k in image_keys:
                    d = g[f"{group}/{k}"]
                    if d.shape != (n, 84, 84, 3) or d.dtype != np.uint8:
                        fail(f"{ep}/{group}/{k}: shape {d.shape} dtype {d.dtype}")
                    if d.compression != "gzip" or d.chunks is None:
                        fail(f"{ep}/{group}/{k}: not chunked+gzip ({d.chunks}, {d.compression})")
            for attr in ("operator", "interface", "task", "ds4d_version"):
                if not isinstance(g.attrs[attr], str):
                    fail(f"{ep} attr {attr} is {type(g.attrs[attr]).__name__}")
        if total != int(f["data"].attrs["total"]):
            fail(f"total {f['data'].attrs['total']} != sum of num_samples {total}")
        out["total"] = total
        out["masks"] = {k: [e.decode("utf-8") for e in np.array(f[f"mask/{k}"][:])] for k in f["mask"].keys()}
        out["rejected"] = {k: f[f"rejected/{k}"].attrs["reason"] for k in f.get("rejected", {}).keys()}
        first = demos[0]
        out["first_image_checksum"] = int(f[f"data/{first}/obs/{image_keys[0]}"][()].astype(np.int64).sum()) if image_keys else 0
        out["first_action"] = f[f"data/{first}/actions"][0].tolist()
        out["input_stream_columns"] = json.loads(f[f"data/{first}/input_stream"].attrs["columns"])
        out["env_kwargs"] = env_meta["env_kwargs"]
        out["env_type"] = env_meta["type"]
        # robomimic's get_shape_metadata_from_dataset: action dim and every obs key's shape
        out["action_dim"] = int(f[f"data/{first}/actions"].shape[1])
        out["obs_shapes"] = {k: list(f[f"data/{first}/obs/{k}"].shape[1:]) for k in f[f"data/{first}/obs"].keys()}
        g = f[f"data/{first}"]
        def plain(v):
            if isinstance(v, str):
                return v
            v = float(v)
            return None if v != v else v
        out["first_demo_attrs"] = {k: plain(v) for k, v in g.attrs.items()}
        out["first_dones"] = g["dones"][()].astype(int).tolist()
        out["num_samples"] = {ep: int(f[f"data/{ep}"].attrs["num_samples"]) for ep in demos}
        if "step_wall_s" in g:
            out["step_wall_s_len"] = int(g["step_wall_s"].shape[0])
        # masks are byte strings, as robomimic's FileUtils reads them
        for k in f["mask"].keys():
            if f[f"mask/{k}"].dtype.kind != "S":
                fail(f"mask/{k} dtype {f[f'mask/{k}'].dtype}")
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(",") if sys.argv[2] else [], sys.argv[3].split(",") if len(sys.argv) > 3 and sys.argv[3] else [])
