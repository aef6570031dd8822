"""Frames of bco's environments, drawn by Gymnasium's own env of the same id.

bco steps its envs in Rust and draws nothing itself: at the first ``render()`` it makes
Gymnasium's env of the same id with the same ``render_mode``, and before each frame copies
bco's exact physical state into it (classic control: ``unwrapped.state``, with Pendulum's last
torque for its arrow; MuJoCo: ``set_state(qpos, qvel)``). A frame of ``bco/ID`` is therefore
Gymnasium's frame of the same state, pixel for pixel, and the envs render in the modes and at
the frame rates Gymnasium's do (:data:`METADATA`).

The MuJoCo envs take Gymnasium's render options at make (:data:`MUJOCO_RENDER_OPTIONS`:
``width``, ``height``, ``camera_id``, ``camera_name``, ``default_camera_config``, ``max_geom``,
``visual_options``), which go to Gymnasium's env that draws and nowhere else: bco's dynamics
do not see them. ``gymnasium.make("bco/HalfCheetah-v5", render_mode="rgb_array", width=64,
height=48, camera_id=0)`` draws Gymnasium's 64 x 48 frame from the model's camera 0.

Gymnasium's renderers need what Gymnasium's do: pygame (``pip install
"gymnasium[classic-control]"``) for the classic-control envs, and for the MuJoCo envs an
OpenGL backend chosen by ``MUJOCO_GL`` before ``mujoco`` is first imported: ``glfw`` (the
default) needs a display; without one, ``MUJOCO_GL=egl`` (a GPU's EGL, or Mesa's) or
``MUJOCO_GL=osmesa`` (software). Where none can start, the first ``render()`` says which to
install; making the env never fails for that.
"""

from __future__ import annotations

import operator
import os
import sys
from typing import Any, Callable, NoReturn, Optional

import numpy as np
import gymnasium as gym

__all__ = [
    "METADATA",
    "RENDER_MODES",
    "MUJOCO_RENDER_OPTIONS",
    "metadata",
    "check_render_mode",
    "check_render_options",
    "Renderer",
]

_CLASSIC_MODES = ["human", "rgb_array"]
_MUJOCO_MODES = ["human", "rgb_array", "depth_array", "rgbd_tuple"]

#: Gymnasium 1.4's ``metadata`` of its env of each id (``render_fps`` of the MuJoCo envs as
#: their instances give it: one frame per step of ``dt`` seconds).
METADATA: dict[str, dict[str, Any]] = {
    "CartPole-v1": {"render_modes": _CLASSIC_MODES, "render_fps": 50},
    "MountainCar-v0": {"render_modes": _CLASSIC_MODES, "render_fps": 30},
    "MountainCarContinuous-v0": {"render_modes": _CLASSIC_MODES, "render_fps": 30},
    "Pendulum-v1": {"render_modes": _CLASSIC_MODES, "render_fps": 30},
    "Acrobot-v1": {"render_modes": _CLASSIC_MODES, "render_fps": 15},
    "HalfCheetah-v5": {"render_modes": _MUJOCO_MODES, "render_fps": 20},
    "Ant-v5": {"render_modes": _MUJOCO_MODES, "render_fps": 20},
    "Hopper-v5": {"render_modes": _MUJOCO_MODES, "render_fps": 125},
    "Walker2d-v5": {"render_modes": _MUJOCO_MODES, "render_fps": 125},
}

#: Every render mode of some env of bco's (``BcoEnv.metadata`` of the class, which
#: ``gymnasium.make`` reads before an env exists; each env's own lists its modes).
RENDER_MODES = list(_MUJOCO_MODES)

# The dtype Gymnasium's env keeps its state in, after a reset and after a step, where it is
# not float64: the frame is drawn from it, and float32 arithmetic can move a pixel.
_STATE_DTYPES = {
    "MountainCarContinuous-v0": (np.float64, np.float32),
    "Acrobot-v1": (np.float32, np.float64),
}

_MUJOCO_GL_BACKENDS = ("glfw", "egl", "osmesa")

#: The keywords of Gymnasium's ``MujocoEnv`` that only its renderer reads, which bco's MuJoCo
#: envs pass to the Gymnasium env that draws their frames.
MUJOCO_RENDER_OPTIONS = (
    "width",
    "height",
    "camera_id",
    "camera_name",
    "default_camera_config",
    "max_geom",
    "visual_options",
)

_OFFSCREEN_HELP = (
    "MuJoCo draws off-screen through the OpenGL backend that MUJOCO_GL names, read when "
    "mujoco is first imported: without a display set MUJOCO_GL=egl (a GPU driver's EGL, or "
    "Mesa's: Debian's libegl1 and libegl-mesa0) or MUJOCO_GL=osmesa (software: Debian's "
    "libosmesa6) in the environment of the process"
)


def metadata(env_id: str) -> dict[str, Any]:
    """Gymnasium's ``metadata`` of its env ``env_id`` (a copy): ``render_modes`` and
    ``render_fps``; no render modes for an id bco cannot draw."""
    m = METADATA.get(env_id, {"render_modes": []})
    return {"render_modes": list(m["render_modes"]), "render_fps": m.get("render_fps")}


def check_render_mode(env_id: str, render_mode: Optional[str]) -> None:
    """A ``ValueError`` unless ``env_id`` renders in ``render_mode`` (``None`` always does)."""
    if render_mode is None:
        return
    modes = metadata(env_id)["render_modes"]
    if render_mode not in modes:
        raise ValueError(
            f"{env_id} does not render in render_mode={render_mode!r}: "
            f"give one of {modes} (as Gymnasium's {env_id}), or None"
        )


def _is_mujoco(env_id: str) -> bool:
    return "depth_array" in METADATA.get(env_id, {"render_modes": []})["render_modes"]


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, not {type(value).__name__}")
    if value <= 0:
        raise ValueError(f"{name}={value}: give a positive int")


def check_render_options(env_id: str, options: dict[str, Any]) -> dict[str, Any]:
    """The render options of ``env_id``, checked (a copy): a ``TypeError`` for a keyword its
    env does not take, as Gymnasium's env of that id would raise, and for a value of the
    wrong type; a ``ValueError`` for a value out of range. Checks that need the model (a
    camera's id or name, a visual flag) come at the first frame."""
    options = dict(options)
    taken = "render_mode, max_episode_steps"
    if not _is_mujoco(env_id):
        if options:
            raise TypeError(
                f"{env_id} got an unexpected keyword argument {sorted(options)[0]!r}: it takes "
                f"{taken} (Gymnasium's {env_id} draws at one size; the render options "
                f"{', '.join(MUJOCO_RENDER_OPTIONS)} are the MuJoCo envs')"
            )
        return options
    unknown = sorted(k for k in options if k not in MUJOCO_RENDER_OPTIONS)
    if unknown:
        raise TypeError(
            f"{env_id} got an unexpected keyword argument {unknown[0]!r}: it takes {taken}, "
            f"dtype and Gymnasium's render options {', '.join(MUJOCO_RENDER_OPTIONS)}. "
            f"Gymnasium's keywords of the model, the dynamics or the reward (xml_file, "
            f"frame_skip, the reward weights, reset_noise_scale, ...) are not bco's: its "
            f"{env_id} is Gymnasium's with their defaults"
        )
    for name in ("width", "height", "max_geom"):
        if name in options:
            _positive_int(name, options[name])
    camera_id, camera_name = options.get("camera_id"), options.get("camera_name")
    if camera_id is not None:
        if isinstance(camera_id, bool) or not isinstance(camera_id, (int, np.integer)):
            raise TypeError(f"camera_id must be an int or None, not {type(camera_id).__name__}")
        if camera_id < -1:
            raise ValueError(
                f"camera_id={camera_id}: give -1 (the free camera) or a camera of the model "
                "(0, 1, ...)"
            )
    if camera_name is not None and not isinstance(camera_name, str):
        raise TypeError(f"camera_name must be a str or None, not {type(camera_name).__name__}")
    if camera_id is not None and camera_name is not None:
        # Gymnasium's MujocoRenderer refuses both, with a ValueError.
        raise ValueError(
            f"camera_id={camera_id} and camera_name={camera_name!r}: give one of them, "
            "not both"
        )
    for name in ("default_camera_config", "visual_options"):
        value = options.get(name)
        if value is not None and not isinstance(value, dict):
            raise TypeError(f"{name} must be a dict or None, not {type(value).__name__}")
    return options


def _check_against_model(env_id: str, env: Any, options: dict[str, Any]) -> None:
    """What the model decides: a camera id past the model's cameras (MuJoCo would abort the
    process at the frame), a camera name it lacks (Gymnasium would draw the free camera
    instead, silently), a visual flag or camera setting MuJoCo does not have."""
    import mujoco  # imported by Gymnasium's env already

    model = env.model
    cameras = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    listed = ", ".join(f"{i} ({name})" for i, name in enumerate(cameras)) or "none"
    camera_id, camera_name = options.get("camera_id"), options.get("camera_name")
    if camera_id is not None and camera_id >= model.ncam:
        raise ValueError(
            f"camera_id={camera_id}: {env_id}'s model has {model.ncam} camera(s): {listed}; "
            "or -1, the free camera"
        )
    if camera_name is not None and camera_name not in cameras:
        raise ValueError(
            f"camera_name={camera_name!r}: {env_id}'s model has no such camera; its cameras: "
            f"{listed}"
        )
    flags = int(mujoco.mjtVisFlag.mjNVISFLAG)
    for flag in options.get("visual_options") or {}:
        try:
            # An int or a mujoco.mjtVisFlag, as Gymnasium indexes the flags with it.
            index = None if isinstance(flag, bool) else operator.index(flag)
        except TypeError:
            index = None
        if index is None or not 0 <= index < flags:
            raise ValueError(
                f"visual_options key {flag!r}: give a mujoco.mjtVisFlag (e.g. "
                f"mujoco.mjtVisFlag.mjVIS_CONTACTPOINT), below {flags}"
            )
    camera = mujoco.MjvCamera()
    for key in options.get("default_camera_config") or {}:
        if not isinstance(key, str) or key.startswith("_") or not hasattr(camera, key):
            raise ValueError(
                f"default_camera_config key {key!r}: give attributes of mujoco.MjvCamera "
                "(distance, azimuth, elevation, lookat, trackbodyid, type, ...)"
            )


def _has_display() -> bool:
    # Only X11 and Wayland need one named; elsewhere windows open without.
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Renderer:
    """Draws one of bco's envs by Gymnasium's env of the same id, made at the first frame.

    ``get_state`` gives bco's env's physical state (``EnvCore.get_state``); ``options`` are
    Gymnasium's render options (``check_render_options()``), passed to Gymnasium's env when
    it is made; the env tells
    the renderer of its resets and steps (``reset()``, ``stepped()``), after which a
    ``"human"`` renderer draws, as Gymnasium's envs do.

    A MuJoCo frame after a step shows the bodies where the step's last substep found them
    (``mj_step`` computes positions before it integrates), not where ``set_state`` of the
    state after the step would put them. So that the frame is Gymnasium's, Gymnasium's env
    replays what happened since the last frame: the last reset or state set by hand (the env
    tells of those with ``reset()``, ``state_set()``) and the steps since (up to
    ``REPLAYED_STEPS``), as they would have gone in Gymnasium's env, and is checked to
    have reached bco's state bit for bit; otherwise it is put in bco's state by ``set_state``.
    """

    #: The most steps a MuJoCo frame replays (their actions are kept until the next frame).
    REPLAYED_STEPS = 1000

    def __init__(
        self,
        env_id: str,
        render_mode: str,
        get_state: Callable[[], dict[str, np.ndarray]],
        options: Optional[dict[str, Any]] = None,
    ) -> None:
        check_render_mode(env_id, render_mode)
        self.env_id = env_id
        self.render_mode = render_mode
        self.options = check_render_options(env_id, options or {})
        self._get_state = get_state
        self._mujoco = "qpos" in get_state()
        self._env: Optional[gym.Env] = None
        self._started = False
        self._stepped = False
        self._last_action: Optional[np.ndarray] = None
        # MuJoCo, since the last frame: the state the last reset or state_set left (None:
        # neither), whether a reset came, and the actions since (None: over REPLAYED_STEPS).
        self._origin: Optional[dict[str, np.ndarray]] = None
        self._was_reset = False
        self._actions: Optional[list[np.ndarray]] = []

    def reset(self) -> None:
        """The env was reset."""
        self._stepped = False
        self._last_action = None
        if self._mujoco:
            self._was_reset = True
            self.state_set()
        if self.render_mode == "human":
            self.render()

    def state_set(self) -> None:
        """The env's state was set by hand (``set_state``)."""
        if self._mujoco:
            self._origin = self._get_state()
            self._actions = []

    def stepped(self, action: Any) -> None:
        """The env took ``action``."""
        self._stepped = True
        if self.env_id == "Pendulum-v1":
            # Gymnasium's Pendulum draws its last torque as an arrow.
            self._last_action = np.array(action, copy=True)
        if self._mujoco and self._actions is not None:
            if len(self._actions) < self.REPLAYED_STEPS:
                self._actions.append(np.array(action, copy=True))
            else:
                self._actions = None
        if self.render_mode == "human":
            self.render()

    def render(self) -> Any:
        """Gymnasium's frame of bco's env's state: what Gymnasium's ``render()`` gives in
        this render mode (an ``(H, W, 3)`` uint8 array for ``"rgb_array"``, ``None`` for
        ``"human"``)."""
        state = self._get_state()
        if all(np.size(v) == 0 for v in state.values()):
            raise gym.error.ResetNeeded(f"{self.env_id}: call reset() before render()")
        if self._started:
            self._copy_state(state)
            return self._env.unwrapped.render()
        # The first frame starts the renderer (a window, a GL context): its failures are
        # explained here.
        self._check_can_start()
        try:
            if self._env is None:
                self._env = gym.make(self.env_id, render_mode=self.render_mode, **self.options)
        except Exception as err:
            self._failed_to_start(err)
        if self.options:
            try:
                _check_against_model(self.env_id, self._env.unwrapped, self.options)
            except ValueError:
                self.close()
                raise
        try:
            self._copy_state(state)
            frame = self._env.unwrapped.render()
        except Exception as err:
            self._failed_to_start(err)
        self._started = True
        return frame

    def _failed_to_start(self, err: Exception) -> NoReturn:
        """Close what started and say what failed: a missing dependency or GL backend."""
        self.close()
        if isinstance(err, gym.error.DependencyNotInstalled) and not self._mujoco:
            raise gym.error.DependencyNotInstalled(
                f"bco draws {self.env_id} with Gymnasium's own {self.env_id}, which "
                f"needs more installed: {err}"
            ) from err
        # (Gymnasium's MuJoCo envs say DependencyNotInstalled also where `import mujoco`
        # fails for its GL backend.)
        raise RuntimeError(self._start_failure(err)) from err

    def close(self) -> None:
        """Close Gymnasium's env (its window or GL context), if made."""
        if self._env is not None:
            env, self._env, self._started = self._env, None, False
            env.close()

    def _copy_state(self, state: dict[str, np.ndarray]) -> None:
        env = self._env.unwrapped
        if self._mujoco:
            self._replay(env, state)
            return
        after_reset, after_step = _STATE_DTYPES.get(self.env_id, (np.float64, np.float64))
        env.state = np.asarray(state["state"], dtype=after_step if self._stepped else after_reset)
        if self.env_id == "Pendulum-v1":
            # As Gymnasium's Pendulum.step computes it, from the action as given.
            u = self._last_action
            env.last_u = None if u is None else np.clip(u, -env.max_torque, env.max_torque)[0]

    def _replay(self, env: Any, state: dict[str, np.ndarray]) -> None:
        import mujoco  # imported by Gymnasium's env already

        if self._origin is not None:
            if self._was_reset:
                # As Gymnasium's reset: cleared data (solver warm start included).
                mujoco.mj_resetData(env.model, env.data)
            env.set_state(self._origin["qpos"], self._origin["qvel"])
        for action in self._actions or []:
            env.do_simulation(action, env.frame_skip)
        self._origin, self._was_reset, self._actions = None, False, []
        if not (
            np.array_equal(env.data.qpos, state["qpos"])
            and np.array_equal(env.data.qvel, state["qvel"])
        ):
            env.set_state(state["qpos"], state["qvel"])

    def _check_can_start(self) -> None:
        """Refuse what would fail inside a C library (a missing display aborts GLFW)."""
        if self.render_mode == "human":
            # pygame opens its window where SDL_VIDEODRIVER says, if set (e.g. "dummy").
            chosen = not self._mujoco and os.environ.get("SDL_VIDEODRIVER")
            if not chosen and not _has_display():
                raise RuntimeError(
                    f"{self.env_id} with render_mode='human' opens a window, and no display "
                    "is set (DISPLAY, WAYLAND_DISPLAY): run where there is one, or draw "
                    "off-screen with render_mode='rgb_array' (gymnasium.wrappers.RecordVideo "
                    "writes those frames to an mp4)"
                )
            return
        if not self._mujoco:
            return
        backend = os.environ.get("MUJOCO_GL")
        # Gymnasium's MuJoCo renderer takes these names only, as spelled here.
        if backend is not None and backend not in _MUJOCO_GL_BACKENDS:
            raise RuntimeError(
                f"cannot render {self.env_id}: MUJOCO_GL={backend!r} is not one of "
                f"{', '.join(_MUJOCO_GL_BACKENDS)}. {_OFFSCREEN_HELP}"
            )
        if backend in (None, "glfw") and not _has_display():
            raise RuntimeError(
                f"cannot render {self.env_id}: MUJOCO_GL is "
                f"{'unset (glfw)' if backend is None else repr(backend)}, which needs a "
                f"display, and none is set (DISPLAY, WAYLAND_DISPLAY). {_OFFSCREEN_HELP}"
            )

    def _start_failure(self, err: Exception) -> str:
        what = f"{type(err).__name__}: {str(err).rstrip('.')}"
        if err.__cause__ is not None:
            what += f" ({type(err.__cause__).__name__}: {str(err.__cause__).rstrip('.')})"
        if self._mujoco:
            backend = os.environ.get("MUJOCO_GL", "glfw")
            return (
                f"cannot start MuJoCo's renderer for {self.env_id} (MUJOCO_GL={backend}): "
                f"{what}. {_OFFSCREEN_HELP}"
            )
        return (
            f"cannot start pygame's renderer for {self.env_id} "
            f"(render_mode={self.render_mode!r}): {what}"
        )
