"""Rendering: a frame of bco's env is Gymnasium's frame of the same state, pixel for pixel;
Gymnasium's RecordVideo and SB3's make_vec_env take bco's envs; a renderer that cannot start
says what to install, at the first frame.

MuJoCo draws off-screen here with OSMesa (software: Debian's libosmesa6, which tools/setup.sh
installs), chosen by MUJOCO_GL, which mujoco reads once, when first imported: it is set below,
at collection, before any test imports mujoco (Gymnasium imports it only when a MuJoCo env is
made), unless MUJOCO_GL is set already or OSMesa is missing (the other tests' MuJoCo envs do not
draw, and need no GL backend). Where a renderer is missing the tests skip, saying why, except
under BCO_REQUIRE_INTEROP=1 (CI), where they fail.
"""

import ctypes.util
import functools
import json
import os
import subprocess
import sys
import textwrap
from typing import Optional

if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("OSMesa"):
    os.environ["MUJOCO_GL"] = "osmesa"

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bco  # noqa: E402

CLASSIC = ["CartPole-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1", "Acrobot-v1"]
REQUIRED = os.environ.get("BCO_REQUIRE_INTEROP") == "1"


def _require(module: str) -> None:
    """Skip without ``module``, unless CI requires every renderer."""
    try:
        __import__(module)
    except ImportError as err:
        if REQUIRED:
            pytest.fail(f"{module} is missing (BCO_REQUIRE_INTEROP=1): {err}")
        pytest.skip(f"{module} is not installed: pip install -r tools/requirements-python.txt")


@functools.lru_cache(maxsize=None)
def _mujoco_cannot_render() -> Optional[str]:
    """Why MuJoCo cannot draw here with this MUJOCO_GL (None where it can): one frame of a
    throwaway env, once per pytest run."""
    probe = gym.make("HalfCheetah-v5", render_mode="rgb_array")
    try:
        probe.reset(seed=0)
        probe.render()
    except Exception as err:  # noqa: BLE001 (any GL failure)
        return f"MuJoCo cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {err}"
    finally:
        probe.close()
    return None


def _require_renderer(env_id: str) -> None:
    _require("mujoco" if env_id not in CLASSIC else "pygame")
    why = None if env_id in CLASSIC else _mujoco_cannot_render()
    if why is not None:
        if REQUIRED:
            pytest.fail(f"{why} (BCO_REQUIRE_INTEROP=1)")
        pytest.skip(why)


def _copy_state(env_id, ours, theirs):
    if env_id in CLASSIC:
        ours.unwrapped.state = np.asarray(theirs.unwrapped.state, dtype=np.float64)
    else:
        data = theirs.unwrapped.data
        ours.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())


@pytest.mark.parametrize("env_id", bco.env_ids())
def test_metadata_is_gymnasiums(env_id):
    ours, theirs = gym.make(f"bco/{env_id}"), gym.make(env_id)
    assert ours.metadata == theirs.metadata
    assert set(ours.metadata["render_modes"]) <= set(bco.BcoEnv.metadata["render_modes"])
    theirs.close()


@pytest.mark.parametrize("env_id", CLASSIC + ["HalfCheetah-v5", "Hopper-v5"])
def test_frames_are_gymnasiums_frames_of_the_same_state(env_id):
    """From one state, the same actions: every frame equal to Gymnasium's, pixel for pixel,
    through an episode's end (both reset, the state copied again)."""
    _require_renderer(env_id)
    steps = 40 if env_id in CLASSIC else 5
    ours = gym.make(f"bco/{env_id}", render_mode="rgb_array")
    theirs = gym.make(env_id, render_mode="rgb_array")
    theirs.reset(seed=5)
    ours.reset(seed=5)
    _copy_state(env_id, ours, theirs)
    space = theirs.action_space
    space.seed(7)
    frames = []
    for t in range(steps + 1):
        # One frame comes after two steps unseen (bco replays both in a MuJoCo env).
        if t != 2:
            a, b = ours.render(), theirs.render()
            assert a.dtype == np.uint8 and a.shape == b.shape, f"step {t}"
            np.testing.assert_array_equal(a, b, err_msg=f"{env_id}: frame {t}")
            frames.append(a)
        action = space.sample()
        _, _, te, tr, _ = ours.step(action)
        theirs.step(action)
        if te or tr:
            theirs.reset(seed=100 + t)
            ours.reset()
            _copy_state(env_id, ours, theirs)
    # The frames show the motion (an env drawing one still frame would not pass).
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])
    ours.close()
    theirs.close()


@pytest.mark.parametrize("mode", ["depth_array", "rgbd_tuple"])
def test_mujoco_depth_frames_are_gymnasiums(mode):
    _require_renderer("HalfCheetah-v5")
    ours = gym.make("bco/HalfCheetah-v5", render_mode=mode)
    theirs = gym.make("HalfCheetah-v5", render_mode=mode)
    theirs.reset(seed=1)
    ours.reset(seed=1)
    _copy_state("HalfCheetah-v5", ours, theirs)
    action = np.linspace(-1, 1, 6, dtype=np.float32)
    ours.step(action)
    theirs.step(action)
    a, b = ours.render(), theirs.render()
    for x, y in zip(a, b) if mode == "rgbd_tuple" else [(a, b)]:
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)
    ours.close()
    theirs.close()


@pytest.mark.parametrize("mode", ["rgb_array", "rgbd_tuple"])
def test_mujoco_render_options_go_to_gymnasiums_renderer(mode):
    """width, height and camera_id reach the Gymnasium env that draws: a 64 x 48 frame,
    Gymnasium's with the same options pixel for pixel, another with camera 0; the dynamics
    do not see them."""
    _require_renderer("HalfCheetah-v5")
    options = dict(width=64, height=48)
    ours = gym.make("bco/HalfCheetah-v5", render_mode=mode, **options)
    tracked = gym.make("bco/HalfCheetah-v5", render_mode=mode, camera_id=0, **options)
    plain = gym.make("bco/HalfCheetah-v5")
    theirs = gym.make("HalfCheetah-v5", render_mode=mode, **options)
    theirs_tracked = gym.make("HalfCheetah-v5", render_mode=mode, camera_id=0, **options)
    for env in (theirs, theirs_tracked):
        env.reset(seed=3)
    data = theirs.unwrapped.data
    for env in (ours, tracked, plain):
        env.reset(seed=3)
        env.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())
    theirs_tracked.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())
    action = np.linspace(-1, 1, 6, dtype=np.float32)
    for t in range(3):
        frames = [env.render() for env in (ours, theirs, tracked, theirs_tracked)]
        if mode == "rgbd_tuple":
            assert frames[0][1].shape == (48, 64)
            frames = [rgb for rgb, _ in frames]
        a, b, c, d = frames
        assert a.shape == (48, 64, 3) and a.dtype == np.uint8, f"step {t}: {a.shape}"
        np.testing.assert_array_equal(a, b, err_msg=f"step {t}")
        np.testing.assert_array_equal(c, d, err_msg=f"step {t}, camera 0")
        # The model's tracking camera sees the cheetah elsewhere than the free camera.
        assert (a != c).mean() > 0.1, f"step {t}"
        obs = [env.step(action)[0] for env in (ours, tracked, plain)]
        np.testing.assert_array_equal(obs[0], obs[2])
        np.testing.assert_array_equal(obs[1], obs[2])
        for env in (theirs, theirs_tracked):
            env.step(action)
    for env in (ours, tracked, plain, theirs, theirs_tracked):
        env.close()


def test_render_options_are_refused_clearly():
    """A keyword bco's env does not take is a TypeError, as Gymnasium's; a bad value is
    refused at make, or at the first frame where the model decides (a camera id past the
    model's cameras would abort the process inside MuJoCo)."""
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'forward_reward_weight'"
                       r".*width, height, camera_id"):
        gym.make("bco/HalfCheetah-v5", forward_reward_weight=2.0)
    with pytest.raises(TypeError, match=r"CartPole-v1 got an unexpected keyword argument "
                       r"'width'.*MuJoCo envs"):
        gym.make("bco/CartPole-v1", render_mode="rgb_array", width=64)
    with pytest.raises(ValueError, match="give one of them, not both"):
        gym.make("bco/Hopper-v5", render_mode="rgb_array", camera_id=0, camera_name="track")
    with pytest.raises(ValueError, match="width=0: give a positive int"):
        gym.make("bco/Ant-v5", render_mode="rgb_array", width=0)
    with pytest.raises(TypeError, match="height must be an int"):
        gym.make("bco/Ant-v5", render_mode="rgb_array", height=48.0)
    with pytest.raises(TypeError, match="visual_options must be a dict"):
        gym.make("bco/Ant-v5", render_mode="rgb_array", visual_options=[1])
    _require_renderer("HalfCheetah-v5")
    for options, words in [
        (dict(camera_id=1), r"camera_id=1: HalfCheetah-v5's model has 1 camera\(s\): 0 \(track\)"),
        (dict(camera_name="side"), "camera_name='side': .* no such camera; its cameras: 0"),
        (dict(visual_options={99: True}), "visual_options key 99: give a mujoco.mjtVisFlag"),
        (dict(default_camera_config={"zoom": 2.0}), "'zoom': give attributes of mujoco.MjvCamera"),
    ]:
        env = gym.make("bco/HalfCheetah-v5", render_mode="rgb_array", **options)
        env.reset(seed=0)
        with pytest.raises(ValueError, match=words):
            env.render()
        env.step(env.action_space.sample())  # the env still steps
        env.close()
    # The names Gymnasium's renderer takes are taken: the model's camera by name, a flag.
    import mujoco

    env = gym.make("bco/HalfCheetah-v5", render_mode="rgb_array", width=32, height=32,
                   camera_name="track", max_geom=500,
                   visual_options={mujoco.mjtVisFlag.mjVIS_CONTACTPOINT: True},
                   default_camera_config={"distance": 2.0})
    env.reset(seed=0)
    assert env.render().shape == (32, 32, 3)
    env.close()


def test_an_env_made_directly_renders_and_says_when_it_cannot():
    _require("pygame")
    env = bco.BcoEnv("Pendulum-v1", render_mode="rgb_array")
    assert env.metadata == gym.make("Pendulum-v1").metadata
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.render()
    env.reset(seed=0)
    first = env.render()
    env.step(np.array([1.5], dtype=np.float32))
    # Gymnasium's Pendulum draws the last torque: bco's frame has it too.
    theirs = gym.make("Pendulum-v1", render_mode="rgb_array").unwrapped
    theirs.reset(seed=0)
    theirs.state = env.state.copy()
    theirs.last_u = np.float32(1.5)
    np.testing.assert_array_equal(env.render(), theirs.render())
    assert not np.array_equal(first, theirs.render())
    env.close()
    with pytest.raises(ValueError, match=r"render_mode='depth_array'.*\['human', 'rgb_array'\]"):
        gym.make("bco/CartPole-v1", render_mode="depth_array")
    unrendered = gym.make("bco/CartPole-v1").unwrapped
    unrendered.reset(seed=0)
    assert unrendered.render() is None


@pytest.mark.parametrize("env_id,steps", [("CartPole-v1", 12), ("HalfCheetah-v5", 5)])
def test_record_video_writes_an_mp4_of_the_episode(env_id, steps, tmp_path):
    """Gymnasium's RecordVideo (moviepy) writes an mp4 that imageio's ffmpeg reads back
    as the frames bco's env drew."""
    _require_renderer(env_id)
    _require("moviepy")
    import imageio.v3 as iio

    env = gym.wrappers.RecordVideo(
        gym.make(f"bco/{env_id}", render_mode="rgb_array"), str(tmp_path), name_prefix="episode"
    )
    env.reset(seed=0)
    env.action_space.seed(0)
    drawn = [env.render()]
    for _ in range(steps):
        env.step(env.action_space.sample())
        drawn.append(env.render())
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    assert iio.immeta(video, plugin="FFMPEG")["fps"] == env.metadata["render_fps"]
    frames = iio.imread(video, plugin="FFMPEG")
    # ffmpeg reads back one frame fewer than moviepy wrote (the last one's duration).
    assert len(drawn) - 1 <= len(frames) <= len(drawn)
    for i, frame in enumerate(frames):
        assert frame.shape == drawn[i].shape
        # Lossy h264: within 3 grey levels on average (measured: 0.1 for CartPole, 1.5 for
        # HalfCheetah's checkered floor; a blank frame is ~200 off).
        err = np.abs(frame.astype(np.int16) - drawn[i].astype(np.int16)).mean()
        assert err < 3, f"frame {i}: mean error {err:.2f}"


def test_a_vector_of_envs_renders_as_gymnasiums_sync_vector_env():
    """bco's Rust-stepped vector env draws nothing and says what does: Gymnasium's sync
    vector env of bco's envs, which gives one frame per env."""
    _require("pygame")
    with pytest.raises(ValueError, match='vectorization_mode="sync"'):
        gym.make_vec("bco/CartPole-v1", num_envs=2, render_mode="rgb_array")
    venv = gym.make_vec(
        "bco/CartPole-v1", num_envs=2, vectorization_mode="sync", render_mode="rgb_array"
    )
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2
    for frame, env in zip(frames, venv.envs):
        np.testing.assert_array_equal(frame, env.render())
    assert not np.array_equal(frames[0], frames[1])  # two starts, two pictures
    venv.close()


def test_sb3_make_vec_env_takes_bco_ids():
    """SB3's one-liner makes each env with render_mode="rgb_array"; its render() tiles them."""
    _require("pygame")
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("bco/CartPole-v1", n_envs=4, seed=0)
    venv.reset()
    venv.step(np.zeros(4, dtype=np.int64))
    assert venv.render_mode == "rgb_array"
    image = venv.render()
    assert image.shape == (2 * 400, 2 * 600, 3) and image.dtype == np.uint8
    inner = venv.envs[0].unwrapped
    assert isinstance(inner, bco.BcoEnv)
    np.testing.assert_array_equal(image[:400, :600], inner.render())
    venv.close()


_FAILURES = textwrap.dedent(
    """
    import json, os, sys
    import gymnasium as gym, bco

    def first_render(env_id, mode, **environ):
        for key in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY",
                    "SDL_VIDEODRIVER"):
            os.environ.pop(key, None)
        os.environ.update(environ)
        env = gym.make("bco/" + env_id, render_mode=mode)  # never fails for the renderer
        try:
            env.reset(seed=0)  # "human" draws here, as Gymnasium's envs do
        except Exception as err:
            return type(err).__name__ + ": " + str(err)
        try:
            frame = env.render()
        except Exception as err:
            env.step(env.action_space.sample())  # the env still steps
            return type(err).__name__ + ": " + str(err)
        env.step(env.action_space.sample())  # "human" draws again here
        return None if frame is None else "a frame"

    print(json.dumps({
        "bad_backend": first_render("HalfCheetah-v5", "rgb_array", MUJOCO_GL="gl"),
        "no_display": first_render("Hopper-v5", "rgb_array"),
        "human_classic": first_render("CartPole-v1", "human"),
        "human_mujoco": first_render("Ant-v5", "human", MUJOCO_GL="egl"),
        # pygame's window where SDL_VIDEODRIVER says: drawn at reset, each step, render().
        "human_sdl": first_render("CartPole-v1", "human", SDL_VIDEODRIVER="dummy"),
        # A backend that mujoco itself refuses to start: OSMesa under another PyOpenGL
        # platform.
        "start_fails": first_render(
            "Walker2d-v5", "rgb_array", MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="egl"
        ),
    }))
    """
)


def test_a_renderer_that_cannot_start_says_what_to_install():
    _require("mujoco")
    _require("pygame")
    out = subprocess.run(
        [sys.executable, "-c", _FAILURES], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    msg = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("bad_backend", "no_display", "start_fails"):
        assert msg[key] is not None, key
        assert msg[key].startswith("RuntimeError"), msg[key]
        for words in ("MUJOCO_GL=egl", "MUJOCO_GL=osmesa", "libosmesa6", "libegl1"):
            assert words in msg[key], (key, msg[key])
    assert "MUJOCO_GL='gl' is not one of glfw, egl, osmesa" in msg["bad_backend"]
    assert "needs a display" in msg["no_display"]
    assert "PYOPENGL_PLATFORM" in msg["start_fails"]
    assert msg["human_sdl"] is None, msg["human_sdl"]
    for key in ("human_classic", "human_mujoco"):
        assert msg[key] is not None and msg[key].startswith("RuntimeError"), (key, msg[key])
        assert "no display" in msg[key] and "render_mode='rgb_array'" in msg[key], msg[key]
