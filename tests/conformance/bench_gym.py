"""Steps a gymnasium-robotics Fetch env with random actions; prints {"steps_per_s": ...}.

Used by `fetchrl env bench --python PY` so both are measured side by side. Usage: bench_gym.py ID STEPS
"""
import json
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np

gym.register_envs(gymnasium_robotics)
env_id, steps = sys.argv[1], int(sys.argv[2])
env = gym.make(env_id).unwrapped
rng = np.random.default_rng(0)
env.reset(seed=0)
for _ in range(200):
    env.step(rng.uniform(-1, 1, 4))
t0 = time.perf_counter()
reset_time = 0.0
for i in range(steps):
    if i % 50 == 0:
        r = time.perf_counter()
        env.reset(seed=i)
        reset_time += time.perf_counter() - r
    env.step(rng.uniform(-1, 1, 4))
elapsed = time.perf_counter() - t0 - reset_time
print(json.dumps({"steps_per_s": steps / elapsed, "reset_us": reset_time * 1e6 / ((steps + 49) // 50)}))
