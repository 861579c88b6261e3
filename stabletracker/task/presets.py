"""The training tasks the presets use (TaskConfig values), at the task layer so that the
Gymnasium environments (envs.py), SHAC's and the SB3 baselines' presets share them without
importing one another. Each choice was measured on held-out validation loops, never on 8/B/D
(docs/training.md gives the measurements).
"""

from __future__ import annotations

import dataclasses

from stabletracker.targets import RandomPathConfig
from stabletracker.task.config import TaskConfig
from stabletracker.task.reward import RewardWeights


def quick_task_d3() -> TaskConfig:
    """The task PPO and SAC train on (and SHAC's quick recipe before it was distance-conditioned,
    docs/training.md): the paper's 16-number observation at a fixed d = 3 m, 256 agents in 32 scenes."""
    # Perception weight c0 = 0.25 instead of VisFly's 0.05: with 0.05 the drone settled 0.23 m
    # above the target (|e_V| 0.13-0.38 on the test shapes), because cos-shaped R_per is flat near
    # its optimum; 0.25 brought |e_V| to 0.02-0.10 up to 2 m/s (docs/training.md, same seed).
    # Path speeds 0.5-5 m/s per control point instead of 0-4: a loop spends its time on its slow
    # parts, so with 0-4 m/s only 10 % of the training time was at >= 3 m/s (the bar's top speed)
    # and 2.4 % at >= 5 m/s^2 of turning acceleration; with 0.5-5 m/s 29 % and 7.8 %
    # (SampledTrajectory.time_share). Over seeds 0-5 the median lost fraction on the validation
    # suite went from 5.2 % to 2.2 %, at 4 m/s from 18.9 % to 8.8 % (docs/training.md).
    # Random starts banked up to 90 deg (the paper starts level): the policies trained from level
    # starts flipped over after levelling out from a 75 deg bank (recovery suite, 31 % lost, median
    # of seeds 0-3) and on one test shape at a tight corner. With banked starts 6.9 %, and the
    # validation medians fell too (2.2 -> 1.2 % overall, 8.8 -> 4.7 % at 4 m/s; docs/training.md).
    # Targets re-drawn every 1000 control steps (one 30 s episode) so that ~6 M steps still see
    # hundreds of different paths.
    # Unmirrored loops (all turning left), as the shipped PPO/SAC policies were trained, so that
    # their recorded commands still reproduce them; SHAC's quick preset mirrors half (below).
    return TaskConfig(num_scenes=32, agents_per_scene=8, redraw_every_steps=1000,
                      reward=RewardWeights(perception=0.25),
                      paths=RandomPathConfig(speed_min_mps=0.5, speed_max_mps=5.0, mirror_fraction=0.0),
                      start_tilt_max_deg=90.0)


def quick_task() -> TaskConfig:
    """The task of SHAC's quick recipe: the distance-conditioned tracker (docs/training.md, "The
    distance-conditioned recipe"), on :func:`quick_task_d3` plus what it needs."""
    # * d drawn per agent from 1-6 m at every start and re-drawn mid-flight 0.1 times per s, and
    #   observed (18 numbers): the policy holds any d instead of the 3 m it was trained at.
    # * The attitude observed in the heading frame (yaw removed, w >= 0). With the paper's q_W the
    #   policies failed from the front on half the validation loops (15 % lost at 1 m/s, 80-90 %
    #   on the loops heading south/west): every training start had yaw in [pi, 3 pi), i.e. w <= 0,
    #   so evaluation starts with w > 0 were unfamiliar inputs. Heading-frame: 0 % lost.
    # * An image-centring term (c_img per rad), c1 per m of distance error and a penalty on the
    #   velocity relative to the target (0.02 per m/s): with c1 = 0.02 the range error was
    #   0.17-0.53 m at 1-2 m/s at 1.5 and 4.5 m; the image term alone taught the policy to orbit
    #   the target at ~1 rad/s, 0.6-0.8 m above it, nose tilted at it (the relative-velocity term
    #   stops that).
    # * Half the loops mirrored (turning right): every loop used to turn left and the policies
    #   held the distance in left turns only (|e_d| 0.14 m on a validation loop at 3 m/s, 0.90 m
    #   on its mirror image). Judged then on the `validation_bar` suite: image 0.45 per rad with
    #   a 0.005 rad smoothing (slow |e_V| 0.063 -> 0.044 on seed 0) and c1 = 0.15 per m. Image
    #   0.5-0.6 centred better but lost the target in tight turns at 3 m/s (4.6-68 %).
    # * Not the slow-target vertical pull (`reward.image_slow_vertical=0.45`): it centres every
    #   seed (slow |e_V| 0.018-0.027) but its 10-seed sweep passed the bar on 6, against 8.
    # * 128 scenes of 8 agents: SHAC's window costs the simulator's per-step overhead more than
    #   its width (algorithms/shac/config.py).
    base = quick_task_d3()
    return dataclasses.replace(
        base, num_scenes=128, distance_range_m=(1.0, 6.0), distance_changes_per_s=0.1, obs_distance=True,
        obs_attitude="heading", paths=dataclasses.replace(base.paths, mirror_fraction=0.5),
        reward=dataclasses.replace(
            base.reward, image=0.45, image_smooth_rad=0.005, distance=0.15, relative_velocity=0.02
        ),
    )  # fmt: skip
