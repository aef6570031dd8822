#!/bin/bash
# What a new user does with the wheel, checked step by step: run by tools/test_wheel.sh inside a
# clean root filesystem (Python and pip, nothing of Rust, a C compiler, libhdf5 or a clone of
# bco), as a non-root user in an empty home. Every step asserts what it printed or wrote.
#
#     wheel_checks.sh WHEEL      # the wheel's dependencies are in the wheel's own folder
set -euo pipefail
wheel="$1"
wheels="$(dirname "$wheel")"
inputs=/opt/bco-test
cd "$HOME"

say() { echo "wheel_checks: $*"; }
fail() { echo "wheel_checks: FAILED: $*" >&2; exit 1; }
# expect FILE PATTERN...: each extended regular expression must match a line of FILE.
expect() {
  local file="$1" p
  shift
  for p in "$@"; do
    grep -Eq -- "$p" "$file" || { cat "$file" >&2; fail "no line of $file matches /$p/"; }
  done
}
now() { date +%s.%N; }
elapsed() { python3 -c "print(f'{$2 - $1:.2f}')"; }

[[ "$(id -u)" != 0 ]] || fail "must run as a non-root user"

# ---- install -------------------------------------------------------------------------------
python3 -m venv venv
t0=$(now)
venv/bin/pip install --quiet --disable-pip-version-check --no-index --find-links "$wheels" \
  "$wheel"
t1=$(now)
say "pip install of the wheel and its dependencies from the local cache: $(elapsed "$t0" "$t1") s"
export PATH="$HOME/venv/bin:$PATH"
bco="$HOME/venv/bin/bco"
[[ "$(command -v bco)" == "$bco" ]] || fail "bco is not the venv's"

# The timings the wheel promises (printed; docs/benchmarks.md records them): medians of 7.
python3 - <<'EOF'
import statistics, subprocess, sys, time
def median_seconds(cmd):
    times = []
    for _ in range(7):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t)
    return statistics.median(times)
py = sys.executable
help_s = median_seconds(["bco", "--help"])
gym_s = median_seconds([py, "-c", "import gymnasium"])
both_s = median_seconds([py, "-c", "import gymnasium, bco"])
print(f"wheel_checks: `bco --help` {help_s:.3f} s; `import gymnasium` {gym_s:.3f} s, "
      f"with `import bco` {both_s:.3f} s (+{both_s - gym_s:.3f} s)")
EOF

# ---- the command line ----------------------------------------------------------------------
bco --version >version.txt
expect version.txt '^bco [0-9]+\.[0-9]+\.[0-9]+'
bco --help >help.txt
expect help.txt 'Usage: bco' 'sweep'
bco envs >envs.txt
expect envs.txt 'MountainCar-v0' 'CartPole-v1' 'HalfCheetah-v5' 'Ant-v5' 'Walker2d-v5'
say "bco envs: $(grep -c -- '-v[0-9]' envs.txt) environments"

bco demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 \
  --seed 0 --out demos >collect.txt 2>&1
bco demos info demos >info.txt
expect info.txt '^episodes +30 \(30 with actions\)' '^env +MountainCar-v0'
[[ -f demos/data/main_data.hdf5 ]] || fail "no demos/data/main_data.hdf5"

# README's first experiment (and docs/getting-started.md's), as written there.
bco train --algo bco-star --env MountainCar-v0 --demos demos --labeled 1 --expert scripted \
  --expert-epsilon 0.01 --out runs/star >train.txt 2>&1
expect train.txt '^iter +env steps +return +normalized' '^ +2 +[0-9]+ +-[0-9.]+ ± [0-9.]+ +[0-9.]+'
[[ -f runs/star/progress.csv && -f runs/star/summary.json ]] || fail "runs/star is incomplete"
bco report runs/star >report.txt
expect report.txt 'bco-star K=1 \(seed 0\)' '^ +2 +[0-9]+ +[0-9.]+$'
say "bco train --algo bco-star from one labeled demonstration, and bco report: ok"
cat report.txt
# README's Python lines: the same run, which bco.train resumes (already finished).
python3 - <<'EOF'
import bco
run = bco.train("bco-star", env="MountainCar-v0", demos="demos", labeled=1, seed=0,
                out="runs/star", expert="scripted", expert_epsilon=0.01)
print(run.normalized_reward)
assert run.normalized_reward == run.progress[-1]["normalized_reward"], run.progress
EOF
say "README's bco.train: it resumed the CLI's finished run"

# The demo's config, for tools/test_wheel.sh to compare with the clone's build.
mkdir -p same
sed 's|^demos = .*|demos = "demos"|' "$inputs/configs/mountaincar-demo.toml" >same/demo.toml
(cd same && bco demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
  --episodes 30 --seed 0 --out demos >/dev/null && bco run demo.toml --seed 0 --out installed \
  >/dev/null)
[[ -f same/installed/progress.csv ]] || fail "the demo's config wrote no progress.csv"

# sweep submit --dry-run: job scripts that call this bco by its absolute path.
mkdir -p sweep/configs sweep/sweeps
cp "$inputs/configs/mountaincar-demo.toml" sweep/configs/
cp "$inputs/sweeps/mountaincar-small.toml" sweep/sweeps/
(cd sweep && bco sweep submit sweeps/mountaincar-small.toml --dry-run --cpus 1 >../submit.txt)
expect submit.txt 'dry run: nothing submitted' "^exec '$bco' --threads 1 sweep task"
if grep -Eq 'cargo|target/(debug|release)|/opt/bco-test' submit.txt; then
  fail "the job scripts name something of a clone"
fi
say "bco sweep submit --dry-run: the job scripts call $bco"

# ---- Python: the Python guide's snippet (docs/guide/python.md) -------------------------------
python3 - <<'EOF'
import gymnasium as gym
import numpy as np
import bco

env = gym.make("bco/HalfCheetah-v5")
obs, _ = env.reset(seed=0)
assert obs.shape == (17,) and obs.dtype == np.float32, obs
obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
assert np.isfinite(reward) and not terminated and not truncated
venv = bco.make_vec("bco/HalfCheetah-v5", num_envs=16, num_threads=2)
obs, _ = venv.reset(seed=0)
assert obs.shape == (16, 17), obs.shape
for _ in range(10):
    obs, rewards, *_ = venv.step(venv.action_space.sample())
assert rewards.shape == (16,) and np.isfinite(rewards).all()
demos = bco.Demonstrations.load("demos")
assert len(demos) == 30, len(demos)
run = bco.train("bco-star", env="MountainCar-v0", demos=demos, labeled=1, seed=0,
                out="runs/py-star", expert="scripted", expert_epsilon=0.01,
                eval_episodes=20, config={"bco_star": {"max_iterations": 1}})
assert [row["iteration"] for row in run.progress] == [0, 1], run.progress
obs, _ = gym.make("bco/MountainCar-v0").reset(seed=0)
action, _ = run.policy.predict(obs, deterministic=True)
policy = bco.Policy.load("runs/py-star/policy.safetensors")
again, _ = policy.predict(obs, deterministic=True)
assert int(action) == int(again) and 0 <= int(action) < 3, (action, again)
print("wheel_checks: the Python guide's snippet: ok (HalfCheetah-v5, make_vec x16, "
      f"Demonstrations, train, predict -> {int(action)}, Policy.load)")
EOF

# ---- Python: a user's own Gymnasium env, from Python and from the CLI (py:MODULE:ID) ----------
mkdir -p own
cat >own/line_world.py <<'EOF'
"""A user's own env: a point on a line that must reach 0; registered as LineWorld-v0."""
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class LineWorld(gym.Env):
    def __init__(self):
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.1 * (int(action) - 1), -1.0, 1.0))
        return np.array([self.x], np.float32), -abs(self.x), False, False, {}


gym.register("LineWorld-v0", entry_point=LineWorld, max_episode_steps=30)
EOF
(
  cd own
  python3 - <<'EOF'
import numpy as np
import bco
import line_world

episodes = []
for seed in range(8):
    env = line_world.LineWorld()
    obs, _ = env.reset(seed=seed)
    observations, actions = [obs], []
    for _ in range(30):
        a = 0 if obs[0] > 0.05 else (2 if obs[0] < -0.05 else 1)
        obs, *_ = env.step(a)
        observations.append(obs)
        actions.append(a)
    episode = {"observations": np.array(observations)}
    if seed == 0:
        episode["actions"] = np.array(actions)
    episodes.append(episode)
demos = bco.Demonstrations.from_episodes("LineWorld-v0", episodes)
run = bco.train("bco-star", env="LineWorld-v0", demos=demos, labeled=1, seed=0,
                out="runs/line", eval_episodes=10, config={"bco_star": {"max_iterations": 1}})
assert len(run.progress) == 2, run.progress
print("wheel_checks: bco.train on a user's own Gymnasium env: ok, normalized reward "
      f"{run.progress[-1]['normalized_reward']:.3f}")
EOF
  bco eval --env py:line_world:LineWorld-v0 --policy random --episodes 5 --seed 0 >eval.txt
)
expect own/eval.txt 'LineWorld-v0'
say "bco eval --env py:line_world:LineWorld-v0 (a Python env inside the installed CLI): ok"

# ---- bad input ---------------------------------------------------------------------------------
# A gymnasium without the MuJoCo models: a message naming the file and the fix, from the CLI and
# from Python, not a crash.
assets="$(python3 -c 'import gymnasium, os; print(os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets"))')"
mv "$assets" "$assets.away"
if bco eval --env HalfCheetah-v5 --policy random --episodes 1 >/dev/null 2>models.txt; then
  fail "HalfCheetah-v5 ran without its model"
fi
expect models.txt 'half_cheetah.xml is missing' 'pip install --force-reinstall'
python3 - <<'EOF'
import gymnasium as gym
import bco
try:
    gym.make("bco/HalfCheetah-v5")
except FileNotFoundError as e:
    assert "pip install --force-reinstall" in str(e), e
else:
    raise SystemExit("gym.make ran HalfCheetah-v5 without its model")
EOF
mv "$assets.away" "$assets"
say "a gymnasium without the MuJoCo models: a clear error (CLI and Python)"

# Another platform: pip refuses the wheel, naming why (an interpreter below 3.10 is
# tools/test_wheel.sh's check: it needs that interpreter, which this root filesystem lacks).
if pip install --dry-run --no-deps --platform macosx_11_0_arm64 --only-binary=:all: \
    --target "$HOME/mac" "$wheel" >mac.txt 2>&1; then
  fail "pip would install the wheel on macOS"
fi
expect mac.txt 'is not a supported wheel on this platform'
say "macOS: pip refuses the wheel, saying why"

say "all passed"
