#!/usr/bin/env python3
"""Python's side of bco's dataset interop tests (crates/bco-demos/tests/formats.rs).

  minari_interop.py probe [--collector]
      Exit 0 when Minari's HDF5 storage (and, with --collector, `minari.DataCollector`) can
      be used here.
  minari_interop.py check DIR EXPECTED.json [DIR EXPECTED.json ...]
      Open each dataset bco wrote in DIR with `minari.MinariDataset(DIR/data)` (and with
      `minari.load_dataset` when DIR is MINARI_DATASETS_PATH/<dataset_id>) and compare it
      with EXPECTED.json, written by the test: counts, spaces, env spec, dtypes (the
      observations' the env's: float64 for Gymnasium's MuJoCo envs), shapes and every value,
      and make the env with `recover_environment()`.
  minari_interop.py create ROOT EPISODES SEED REPORT.json ENV_ID=DATASET_ID [...]
      For each env, collect EPISODES episodes of a seeded random policy with
      `minari.DataCollector`, create the dataset under ROOT (as MINARI_DATASETS_PATH), and
      write what Minari reports about them (a list) to REPORT.json.
  minari_interop.py combine ROOT NEW_ID ID [ID ...]
      `minari.combine_datasets` the datasets ROOT/ID (ROOT as MINARI_DATASETS_PATH) into
      ROOT/NEW_ID.
  minari_interop.py npz-check FILE EXPECTED.json [FILE EXPECTED.json ...]
      `np.load` an npz bco wrote and check Stable-Baselines' arrays (names, dtypes, shapes,
      values) against EXPECTED.json.
  minari_interop.py npz-create DIR EPISODES SEED REPORT.json ENV_ID [...]
      For each env, record a seeded random policy as stable_baselines' `generate_expert_traj`
      does, save it to DIR/ENV_ID.npz with `np.savez`, and report the arrays' facts (a list).
  minari_interop.py flips DIR SEED
      Collect 2 episodes of CartPole-v1 (a random policy seeded with SEED) with
      `minari.DataCollector` into DIR/data, as Minari writes it (no `bco_sha256`), then flip
      each byte of DIR/data/main_data.hdf5 in turn (XOR 0xFF) and write what h5py reads of the
      damaged file to DIR/h5py_flips.json (see `flips`).
  minari_interop.py truncations DIR SEED EVERY
      The same dataset into DIR/data, then cut DIR/data/main_data.hdf5 at every EVERY-th
      length and on either side of each structure's start and end, each cut also with the
      superblock's end-of-file address set to its length, and write what h5py reads of each
      to DIR/h5py_truncations.json (see `truncations`).

Every command exits with status 3, printing the import error, when the packages it needs are
missing; install them with `pip install -r tools/requirements-interop.txt`.
"""

import hashlib
import json
import math
import os
import sys
import warnings


def fail(msg):
    print(f"minari_interop: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def need(what="minari"):
    """Import what a command uses (`numpy`, `gymnasium`, `minari` or `collector`, each
    needing the ones before it), or exit 3 saying what is missing."""
    levels = ["numpy", "gymnasium", "minari", "collector"]
    level = levels.index(what)
    try:
        import numpy

        versions = [f"numpy {numpy.__version__}"]
        if level >= 1:
            import gymnasium

            versions.append(f"gymnasium {gymnasium.__version__}")
        if level >= 2:
            import h5py  # noqa: F401
            import minari

            # Minari's HDF5 storage imports PIL (Pillow), which minari[hdf5] does not require.
            from minari.dataset._storages.hdf5_storage import HDF5Storage  # noqa: F401

            versions.append(f"minari {minari.__version__}")
        if level >= 3:
            # DataCollector's episode buffer needs jax.tree_util (the minari[create] extra).
            import jax.tree_util  # noqa: F401
    except Exception as e:  # ImportError, or a broken install
        print(f"{type(e).__name__}: {e}")
        sys.exit(3)
    return ", ".join(versions)


def same(name, got, want):
    if got != want:
        fail(f"{name}: got {got!r}, expected {want!r}")


def check(directory, expected_path):
    import gymnasium as gym
    import h5py
    import minari
    import numpy as np

    with open(expected_path) as f:
        want = json.load(f)
    data_path = os.path.join(directory, "data")
    ds = minari.MinariDataset(data_path)
    env_id = want["env_id"]

    same("total_episodes", ds.total_episodes, len(want["episodes"]))
    same("total_steps", ds.total_steps, sum(len(e["rewards"]) for e in want["episodes"]))
    same("dataset id", ds.id, want["dataset_id"])
    same("minari_version", ds.minari_version, minari.__version__)
    spec = ds.spec  # parses the dataset id; fails on a malformed one
    same("spec.total_episodes", spec.total_episodes, len(want["episodes"]))

    env = gym.make(env_id)
    same("observation_space", ds.observation_space, env.observation_space)
    same("action_space", ds.action_space, env.action_space)
    same("env_spec", ds.env_spec, gym.spec(env_id))
    recovered = ds.recover_environment()
    same("recovered env id", recovered.spec.id, env_id)
    recovered.close()

    meta = ds.storage.metadata
    for key in ("algorithm_name", "description"):
        if want.get(key) is not None:
            same(key, meta.get(key), want[key])
    if want.get("author") is not None:
        same("author", meta.get("author"), {want["author"]})

    # bco's checksum of main_data.hdf5 (metadata.json's `bco_sha256`) is the file's SHA-256.
    with open(os.path.join(data_path, "metadata.json")) as f:
        raw = json.load(f)
    with open(os.path.join(data_path, "main_data.hdf5"), "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    same("bco_sha256 of main_data.hdf5", raw["bco_sha256"]["main_data.hdf5"], digest)

    episodes = list(ds.iterate_episodes())
    same("episodes iterated", len(episodes), len(want["episodes"]))
    metas = list(ds.storage.get_episode_metadata(range(ds.total_episodes)))
    with h5py.File(os.path.join(data_path, "main_data.hdf5"), "r") as h5:
        for i, (ep, w, m) in enumerate(zip(episodes, want["episodes"], metas)):
            t = len(w["rewards"])
            # float32 for bco's envs, float64 for Gymnasium's MuJoCo envs: the env's dtype.
            obs_dtype = env.observation_space.dtype
            obs = np.asarray(w["observations"], dtype=obs_dtype).reshape(
                (t + 1,) + env.observation_space.shape
            )
            same(f"episode {i} id", ep.id, i)
            same(f"episode {i} observations dtype", ep.observations.dtype, obs_dtype)
            same(f"episode {i} observations shape", ep.observations.shape, obs.shape)
            if not np.array_equal(ep.observations, obs):
                fail(f"episode {i}: observations differ")
            same(f"episode {i} rewards dtype", ep.rewards.dtype, np.float64)
            if not np.array_equal(ep.rewards, np.asarray(w["rewards"], dtype=np.float64)):
                fail(f"episode {i}: rewards differ: {ep.rewards} vs {w['rewards']}")
            for key in ("terminations", "truncations"):
                got = getattr(ep, key)
                same(f"episode {i} {key} dtype", got.dtype, np.bool_)
                if not np.array_equal(got, np.asarray(w[key], dtype=bool)):
                    fail(f"episode {i}: {key} differ")
            same(f"episode {i} seed", m.get("seed"), w["seed"])
            same(f"episode {i} total_steps", int(m["total_steps"]), t)
            if t > 0:
                if not math.isclose(float(m["rewards_sum"]), float(np.sum(ep.rewards))):
                    fail(f"episode {i}: rewards_sum {m['rewards_sum']}")
            same(f"episode {i} infos", ep.infos, {})
            group = h5[f"episode_{i}"]
            # Every dataset carries HDF5's Fletcher32 filter, which h5py (above) verified.
            for key in ("observations", "actions", "rewards", "terminations", "truncations"):
                same(f"episode {i} {key} fletcher32", group[key].fletcher32, True)
            obs_only = bool(group.attrs.get("bco_observation_only", False))
            actions = ep.actions
            if isinstance(env.action_space, gym.spaces.Discrete):
                same(f"episode {i} actions dtype", actions.dtype, np.int64)
                same(f"episode {i} actions shape", actions.shape, (t,))
            else:
                same(f"episode {i} actions dtype", actions.dtype, np.float32)
                same(f"episode {i} actions shape", actions.shape, (t,) + env.action_space.shape)
            if w["actions"] is None:
                same(f"episode {i} bco_observation_only", obs_only, True)
                if isinstance(env.action_space, gym.spaces.Discrete):
                    if not np.all(actions == -1):
                        fail(f"episode {i}: placeholder actions are not all -1")
                elif not np.all(np.isnan(actions)):
                    fail(f"episode {i}: placeholder actions are not all NaN")
            else:
                same(f"episode {i} bco_observation_only", obs_only, False)
                dtype = actions.dtype
                if not np.array_equal(actions, np.asarray(w["actions"], dtype=dtype).reshape(actions.shape)):
                    fail(f"episode {i}: actions differ")
                if not all(env.action_space.contains(a) for a in actions):
                    fail(f"episode {i}: an action is outside {env.action_space}")

    # Sampling goes through the same storage paths as Minari's users do.
    ds.set_seed(0)
    ds.sample_episodes(min(2, ds.total_episodes))

    # And by id, when the directory sits where Minari looks for it.
    root = os.environ.get("MINARI_DATASETS_PATH")
    if root and os.path.abspath(directory) == os.path.abspath(os.path.join(root, want["dataset_id"])):
        by_id = minari.load_dataset(want["dataset_id"])
        same("load_dataset total_steps", by_id.total_steps, ds.total_steps)
    print(f"ok: {ds.total_episodes} episodes, {ds.total_steps} steps of {env_id}")


def random_policy(env, seed):
    env.action_space.seed(seed)
    return lambda obs: env.action_space.sample()


def create(root, episodes, seed, report_path, pairs):
    os.environ["MINARI_DATASETS_PATH"] = root
    import gymnasium as gym
    import numpy as np
    from minari import DataCollector

    reports = []
    for pair in pairs:
        env_id, dataset_id = pair.split("=", 1)
        # Minari records infos only where reset's have the keys step's have (MuJoCo's
        # reset info is empty, its step info is not).
        probe = gym.make(env_id)
        reset_keys = set(probe.reset(seed=seed)[1])
        step_keys = set(probe.step(probe.action_space.sample())[4])
        probe.close()
        env = DataCollector(gym.make(env_id), record_infos=reset_keys == step_keys)
        policy = random_policy(env, seed)
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            while True:
                obs, _, terminated, truncated, _ = env.step(policy(obs))
                if terminated or truncated:
                    break
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = env.create_dataset(
                dataset_id=dataset_id,
                algorithm_name="random",
                author="minari_interop.py",
                description=f"{episodes} random episodes of {env_id}",
            )
        env.close()
        report = {
            "env_id": env_id,
            "path": os.path.join(root, dataset_id),
            "dataset_id": ds.id,
            "total_episodes": ds.total_episodes,
            "total_steps": ds.total_steps,
            "episodes": [],
        }
        metas = list(ds.storage.get_episode_metadata(range(ds.total_episodes)))
        for ep, m in zip(ds.iterate_episodes(), metas):
            report["episodes"].append(
                {
                    "steps": len(ep),
                    # Summed in order, as Rust's `iter().sum()` does (np.sum pairs them up).
                    "return": sum(float(r) for r in ep.rewards),
                    "seed": m.get("seed"),
                    "first_observation": [float(x) for x in ep.observations[0].ravel()],
                    "last_observation": [float(x) for x in ep.observations[-1].ravel()],
                    "first_action": np.asarray(ep.actions[0]).ravel().tolist(),
                    "terminated": bool(ep.terminations[-1]),
                    "truncated": bool(ep.truncations[-1]),
                }
            )
        reports.append(report)
        print(f"created {ds.id}: {ds.total_episodes} episodes, {ds.total_steps} steps")
    with open(report_path, "w") as f:
        json.dump(reports, f)


def h5py_digest(path, total_episodes, total_steps):
    """What h5py reads of the parts of `main_data.hdf5` bco reads, as one SHA-256, or None when
    h5py refuses any of them. Per episode, in order: observations as little-endian float32
    (bco's learners' dtype), actions as int64, rewards as float64, terminations and truncations
    as one byte each, then the `seed` attribute as int64 (8 bytes of 0xFF when absent), each
    array preceded by its length as 8 little-endian bytes."""
    import h5py
    import numpy as np

    h = hashlib.sha256()

    def put(a, dtype):
        a = np.ascontiguousarray(np.asarray(a).astype(dtype, casting="unsafe").ravel())
        h.update(len(a).to_bytes(8, "little"))
        h.update(a.tobytes())

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with h5py.File(path, "r") as f:
                for i in range(total_episodes):
                    g = f[f"episode_{i}"]
                    # A shape no episode of the metadata's total_steps can have is refused
                    # before it is read (as bco does): a damaged one can ask for terabytes.
                    for key in ("observations", "actions", "rewards", "terminations", "truncations"):
                        shape = g[key].shape
                        if not shape or shape[0] > total_steps + 1 or g[key].size > 1 << 24:
                            return None
                    obs = g["observations"][()]
                    if obs.dtype.kind != "f":
                        return None
                    put(obs, "<f4")
                    actions = g["actions"][()]
                    if actions.dtype.kind not in "iu":
                        return None
                    put(actions, "<i8")
                    put(g["rewards"][()], "<f8")
                    for key in ("terminations", "truncations"):
                        put(g[key][()], "u1")
                    seed = g.attrs.get("seed")
                    h.update(b"\xff" * 8 if seed is None else int(seed).to_bytes(8, "little", signed=True))
    except Exception:  # anything h5py refuses to read is a refusal
        return None
    return h.hexdigest()


def minari_wrote(directory, seed):
    """2 episodes of CartPole-v1 (a random policy seeded with SEED) collected with
    `minari.DataCollector` into DIR/data, as Minari writes it (no `bco_sha256`). Returns the
    path of its main_data.hdf5, its bytes, and (total_episodes, total_steps)."""
    import shutil
    import tempfile

    import gymnasium as gym
    from minari import DataCollector

    with tempfile.TemporaryDirectory() as root:
        os.environ["MINARI_DATASETS_PATH"] = root
        env = DataCollector(gym.make("CartPole-v1"))
        policy = random_policy(env, seed)
        for i in range(2):
            obs, _ = env.reset(seed=seed + i)
            while True:
                obs, _, terminated, truncated, _ = env.step(policy(obs))
                if terminated or truncated:
                    break
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env.create_dataset(dataset_id="cartpole/flips-v0", algorithm_name="random")
        env.close()
        data = os.path.join(directory, "data")
        shutil.rmtree(data, ignore_errors=True)
        shutil.copytree(os.path.join(root, "cartpole", "flips-v0", "data"), data)
    main = os.path.join(data, "main_data.hdf5")
    with open(os.path.join(data, "metadata.json")) as f:
        meta = json.load(f)
    total = (meta["total_episodes"], meta["total_steps"])
    with open(main, "rb") as f:
        original = f.read()
    return main, original, total


def flips(directory, seed):
    """The fixture of bco's test that damaged datasets Minari wrote read as h5py reads them
    (crates/bco-demos/tests/corruption.rs): DIR/data as DataCollector leaves it, and
    DIR/h5py_flips.json: {"sha256": the intact file's, "intact": its h5py_digest, "flips":
    {offset: digest, or null where h5py refuses it}} for the offsets whose digest differs from
    the intact file's."""
    import tempfile

    main, original, total = minari_wrote(directory, seed)
    intact = h5py_digest(main, *total)
    if intact is None:
        fail("h5py cannot read the dataset Minari wrote")
    out = {}
    with tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as tmp:
        damaged = os.path.join(tmp, "main_data.hdf5")
        for offset in range(len(original)):
            b = bytearray(original)
            b[offset] ^= 0xFF
            with open(damaged, "wb") as f:
                f.write(b)
            digest = h5py_digest(damaged, *total)
            if digest != intact:
                out[str(offset)] = digest
    with open(os.path.join(directory, "h5py_flips.json"), "w") as f:
        json.dump(
            {"sha256": hashlib.sha256(original).hexdigest(), "intact": intact, "flips": out},
            f,
            indent=0,
        )
    refused = sum(1 for d in out.values() if d is None)
    print(f"{len(original)} flips: {refused} refused by h5py, {len(out) - refused} read as other numbers")


# Where a version 0 superblock (what h5py writes by default, and so Minari) keeps the file's
# end-of-file address, 8 little-endian bytes; libhdf5 refuses a file shorter than it.
EOF_ADDRESS = 40


def structure_ends(path):
    """The offsets where the file's structures begin and end: the superblock's signature and
    fields, each object header (its prefix and its messages), each chunk of data."""
    import h5py

    ends = {8, 56, 96}
    with h5py.File(path, "r") as f:
        objects = [f]
        f.visititems(lambda _, obj: objects.append(obj))
        for obj in objects:
            info = h5py.h5o.get_info(obj.id)
            # A version 1 object header: a 16-byte prefix, then its messages.
            ends.update({info.addr, info.addr + 16, info.addr + 16 + info.hdr.space.total})
            if isinstance(obj, h5py.Dataset) and obj.chunks:
                for i in range(obj.id.get_num_chunks()):
                    chunk = obj.id.get_chunk_info(i)
                    ends.update({chunk.byte_offset, chunk.byte_offset + chunk.size})
    return ends


def truncations(directory, seed, every):
    """The fixture of bco's test that truncated datasets Minari wrote read as h5py reads them
    (crates/bco-demos/tests/truncations.rs): DIR/data as DataCollector leaves it, and
    DIR/h5py_truncations.json: {"sha256", "intact" (as `flips`), "eof_address": the offset
    of the superblock's end-of-file address, "cuts": {length: digest, or null where h5py
    refuses it}, "patched": the same for each cut with the superblock's end-of-file address
    set to the cut's length}, for every EVERY-th length and those on either side of each
    structure's start and end (`structure_ends`). A plain cut is refused by libhdf5's check of
    the end-of-file address; a patched one gets past it, into the structures the cut left out."""
    import struct
    import tempfile

    main, original, total = minari_wrote(directory, seed)
    intact = h5py_digest(main, *total)
    if intact is None:
        fail("h5py cannot read the dataset Minari wrote")
    if original[8] != 0 or struct.unpack_from("<Q", original, EOF_ADDRESS)[0] != len(original):
        fail("the superblock is not version 0 with the end-of-file address at byte 40")
    lengths = set(range(0, len(original), every))
    for end in structure_ends(main):
        lengths.update({end - 1, end, end + 1})
    lengths = sorted(n for n in lengths if 0 <= n < len(original))
    cuts, patched = {}, {}
    with tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as tmp:
        damaged = os.path.join(tmp, "main_data.hdf5")
        for n in lengths:
            b = bytearray(original[:n])
            with open(damaged, "wb") as f:
                f.write(b)
            cuts[str(n)] = h5py_digest(damaged, *total)
            if n >= EOF_ADDRESS + 8:
                struct.pack_into("<Q", b, EOF_ADDRESS, n)
                with open(damaged, "wb") as f:
                    f.write(b)
                patched[str(n)] = h5py_digest(damaged, *total)
    with open(os.path.join(directory, "h5py_truncations.json"), "w") as f:
        json.dump(
            {
                "sha256": hashlib.sha256(original).hexdigest(),
                "intact": intact,
                "eof_address": EOF_ADDRESS,
                "cuts": cuts,
                "patched": patched,
            },
            f,
            indent=0,
        )
    for name, verdicts in (("cuts", cuts), ("patched cuts", patched)):
        refused = sum(1 for d in verdicts.values() if d is None)
        same = sum(1 for d in verdicts.values() if d == intact)
        print(f"{len(verdicts)} {name}: {refused} refused by h5py, {same} read as the intact "
              f"file, {len(verdicts) - refused - same} as other numbers")


def combine(root, new_id, ids):
    os.environ["MINARI_DATASETS_PATH"] = root
    import minari

    datasets = [minari.load_dataset(i) for i in ids]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        combined = minari.combine_datasets(datasets, new_id)
    print(f"combined {ids} into {new_id}: {combined.total_episodes} episodes")


def npz_check(path, expected_path):
    import numpy as np

    with open(expected_path) as f:
        want = json.load(f)
    data = np.load(path)  # no pickle: every array must be numeric
    n = want["rows"]
    same("obs dtype", data["obs"].dtype, np.float32)
    same("obs shape", data["obs"].shape, (n, want["obs_dim"]))
    same("rewards dtype", data["rewards"].dtype, np.float64)
    same("rewards shape", data["rewards"].shape, (n,))
    same("episode_starts dtype", data["episode_starts"].dtype, np.bool_)
    same("episode_starts shape", data["episode_starts"].shape, (n,))
    same("episode_returns dtype", data["episode_returns"].dtype, np.float64)
    if not np.array_equal(data["obs"], np.asarray(want["obs"], dtype=np.float32).reshape(n, -1)):
        fail("obs differ")
    if not np.array_equal(data["rewards"], np.asarray(want["rewards"])):
        fail("rewards differ")
    if not np.array_equal(data["episode_starts"], np.asarray(want["episode_starts"], dtype=bool)):
        fail("episode_starts differ")
    if not np.allclose(data["episode_returns"], np.asarray(want["episode_returns"])):
        fail("episode_returns differ")
    if want["actions"] is None:
        if "actions" in data:
            fail("an observation-only file has `actions`")
    else:
        actions = data["actions"]
        if want["discrete"]:
            same("actions dtype", actions.dtype, np.int64)
            same("actions shape", actions.shape, (n, 1))
        else:
            same("actions dtype", actions.dtype, np.float32)
            same("actions shape", actions.shape, (n, want["act_dim"]))
        if not np.array_equal(actions, np.asarray(want["actions"], dtype=actions.dtype).reshape(actions.shape)):
            fail("actions differ")
    meta = json.loads(bytes(data["bco_meta"]))
    same("bco_meta env_id", meta["env_id"], want["env_id"])
    print(f"ok: {n} rows, {len(data['episode_returns'])} episodes")


def npz_create(directory, episodes, seed, report_path, env_ids):
    reports = []
    for env_id in env_ids:
        path = os.path.join(directory, f"{env_id}.npz")
        report = npz_create_one(env_id, path, episodes, seed)
        report["env_id"] = env_id
        report["path"] = path
        reports.append(report)
    with open(report_path, "w") as f:
        json.dump(reports, f)


def npz_create_one(env_id, path, episodes, seed):
    """generate_expert_traj's loop and array conversions, with a random policy."""
    import gymnasium as gym
    import numpy as np
    from gymnasium import spaces

    env = gym.make(env_id)
    policy = random_policy(env, seed)
    actions, observations, rewards = [], [], []
    episode_returns = np.zeros((episodes,))
    episode_starts = []
    ep_idx = 0
    obs, _ = env.reset(seed=seed)
    episode_starts.append(True)
    reward_sum = 0.0
    while ep_idx < episodes:
        observations.append(obs)
        action = policy(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        actions.append(action)
        rewards.append(reward)
        episode_starts.append(done)
        reward_sum += reward
        if done:
            obs, _ = env.reset(seed=seed + ep_idx + 1)
            episode_returns[ep_idx] = reward_sum
            reward_sum = 0.0
            ep_idx += 1
    observations = np.concatenate(observations).reshape((-1,) + env.observation_space.shape)
    if isinstance(env.action_space, spaces.Box):
        actions = np.concatenate(actions).reshape((-1,) + env.action_space.shape)
    else:
        actions = np.array(actions).reshape((-1, 1))
    rewards = np.array(rewards)
    episode_starts = np.array(episode_starts[:-1])
    np.savez(
        path,
        actions=actions,
        obs=observations,
        rewards=rewards,
        episode_returns=episode_returns,
        episode_starts=episode_starts,
    )
    starts = np.flatnonzero(episode_starts).tolist() + [len(rewards)]
    report = {
        "rows": int(len(rewards)),
        "dtypes": {
            "obs": str(observations.dtype),
            "actions": str(actions.dtype),
            "rewards": str(rewards.dtype),
            "episode_starts": str(episode_starts.dtype),
        },
        "episodes": [
            {
                "rows": b - a,
                "first_observation": [float(x) for x in observations[a]],
                "last_observation": [float(x) for x in observations[b - 1]],
                "first_action": actions[a].tolist(),
                "return_without_last_row": sum(float(r) for r in rewards[a : b - 1]),
                "episode_return": float(episode_returns[k]),
            }
            for k, (a, b) in enumerate(zip(starts, starts[1:]))
        ],
    }
    print(f"wrote {path}: {len(rewards)} rows, {episodes} episodes")
    return report


def pairs(args):
    if not args or len(args) % 2:
        usage()
    return [(args[i], args[i + 1]) for i in range(0, len(args), 2)]


def usage():
    print(__doc__)
    sys.exit(2)


def main(argv):
    if len(argv) < 2:
        usage()
    cmd, args = argv[1], argv[2:]
    if cmd == "probe":
        print(need("collector" if "--collector" in args else "minari"))
    elif cmd == "check":
        need()
        for directory, expected in pairs(args):
            check(directory, expected)
    elif cmd == "create" and len(args) >= 5:
        need("collector")
        create(args[0], int(args[1]), int(args[2]), args[3], args[4:])
    elif cmd == "flips" and len(args) == 2:
        need("collector")
        flips(args[0], int(args[1]))
    elif cmd == "truncations" and len(args) == 3:
        need("collector")
        truncations(args[0], int(args[1]), int(args[2]))
    elif cmd == "combine" and len(args) >= 3:
        need()
        combine(args[0], args[1], args[2:])
    elif cmd == "npz-check":
        need("numpy")
        for path, expected in pairs(args):
            npz_check(path, expected)
    elif cmd == "npz-create" and len(args) >= 5:
        need("gymnasium")
        npz_create(args[0], int(args[1]), int(args[2]), args[3], args[4:])
    else:
        usage()


if __name__ == "__main__":
    main(sys.argv)
