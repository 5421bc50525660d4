#!/usr/bin/env python3
"""MuJoCo's offscreen renderer on this machine, for comparison with origami-sim's renderer.

Renders, at 256 x 256 with RGB + depth read back every frame, either a plane with three
primitives (box, sphere, capsule; no shadows, no reflections; `--scene primitives`) or
Gymnasium-Robotics' FetchPush scene as its model file sets it up (`--scene fetchpush`: the Fetch
robot's meshes, table, block; its own lights and materials), from a fixed camera, and prints
frames per second as JSON.

Setup (outside the tests):
    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==3.5.0 gymnasium-robotics
    MUJOCO_GL=egl /tmp/mjvenv/bin/python scripts/mujoco_render_bench.py      # Mesa llvmpipe via EGL
    MUJOCO_GL=egl /tmp/mjvenv/bin/python scripts/mujoco_render_bench.py --scene fetchpush
    MUJOCO_GL=osmesa /tmp/mjvenv/bin/python scripts/mujoco_render_bench.py   # needs libosmesa6
Pass --ours FPS (e.g. perf's render_fps["256"] or ["256_batch16"]) to print the ratio.
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "osmesa":
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
elif os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

SCENE = """
<mujoco>
  <visual>
    <quality shadowsize="0"/>
    <global offwidth="256" offheight="256"/>
  </visual>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" castshadow="false"/>
    <geom type="plane" size="0.5 0.5 0.01" rgba="0.6 0.6 0.6 1"/>
    <geom type="box" pos="0.1 0 0.04" size="0.05 0.03 0.04" rgba="0.8 0.3 0.2 1"/>
    <geom type="sphere" pos="-0.1 0.06 0.045" size="0.045" rgba="0.2 0.7 0.3 1"/>
    <geom type="capsule" pos="-0.05 -0.1 0.025" euler="90 0 50" size="0.025 0.06" rgba="0.2 0.3 0.8 1"/>
    <camera name="cam" pos="0.05 -0.45 0.4" xyaxes="1 0 0 0 0.66 0.75"/>
  </worldbody>
</mujoco>
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--ours", type=float, default=None, help="origami-sim frames/s to compare")
    ap.add_argument("--scene", choices=["primitives", "fetchpush"], default="primitives")
    args = ap.parse_args()
    if args.scene == "fetchpush":
        import gymnasium_robotics

        xml = os.path.join(
            os.path.dirname(gymnasium_robotics.__file__), "envs", "assets", "fetch", "push.xml"
        )
        model = mujoco.MjModel.from_xml_path(xml)
    else:
        model = mujoco.MjModel.from_xml_string(SCENE)
    # The offscreen buffer must hold the image.
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, args.size)
    model.vis.global_.offheight = max(model.vis.global_.offheight, args.size)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    gl = mujoco.GLContext(args.size, args.size)
    gl.make_current()
    scene = mujoco.MjvScene(model, maxgeom=100)
    cam = mujoco.MjvCamera()
    if args.scene == "fetchpush":
        # A free camera looking at the table and the robot, as Gymnasium-Robotics' default view.
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = [1.3, 0.75, 0.55]
        cam.distance = 2.5
        cam.azimuth = 132.0
        cam.elevation = -14.0
    else:
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = model.camera("cam").id
    opt = mujoco.MjvOption()
    ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx)
    rect = mujoco.MjrRect(0, 0, args.size, args.size)
    rgb = np.empty((args.size, args.size, 3), dtype=np.uint8)
    depth = np.empty((args.size, args.size), dtype=np.float32)

    def frame():
        # One render, colour and depth read back together (as origami-sim does).
        mujoco.mjv_updateScene(model, data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
        mujoco.mjr_render(rect, scene, ctx)
        mujoco.mjr_readPixels(rgb, depth, rect, ctx)

    for _ in range(10):
        frame()
    t0 = time.perf_counter()
    for _ in range(args.frames):
        frame()
    dt = time.perf_counter() - t0
    fps = args.frames / dt
    out = {
        "mujoco": mujoco.__version__,
        "MUJOCO_GL": os.environ["MUJOCO_GL"],
        "scene": args.scene,
        "size": args.size,
        "frames": args.frames,
        "rgbd_fps": fps,
        "object_pixels": int((depth < depth.max()).sum()),
    }
    if args.ours is not None:
        out["ours_fps"] = args.ours
        out["ratio_ours_over_mujoco"] = args.ours / fps
    print(json.dumps(out))


if __name__ == "__main__":
    main()
