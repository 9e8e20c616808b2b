"""Times CoverageControl itself on a world given by `benchmarks.coveragecontrol.speed`.

Run by that module with the Python of a separate environment that has ``coverage-control==1.3.1``
(GPL, never a dependency of ours), so this file imports nothing of our package: only numpy,
coverage_control and ``timing`` (`benchmarks.timing`, standard library only, whose folder that
module puts on the PYTHONPATH). Usage: ``python timing_inside_coveragecontrol.py WORLD.npz
REPEATS``; prints one JSON object. The world file holds ``density`` (nx, ny) float32 with i along x, as CoverageControl's
``WorldIDF`` takes it, ``positions`` (N, 2) and ``actions`` (T, N, 2) velocities (its time step
is 1, so a velocity is the displacement of one step).

Timed, each the median of REPEATS runs after one warm-up run:
- ``step_ms``: one ``StepActions`` + ``ComputeVoronoiCells`` (the step of its environment, with its
  robots' explored maps), mean over the T actions;
- ``voronoi_ms``: ``ComputeVoronoiCells`` alone (the whole Voronoi cells and their moments on the
  world map);
- ``near_optimal_cvt_s``: building ``NearOptimalCVT`` (its ``pLloydNumTries`` × ``pLloydMaxIterations``
  Lloyd descent with its own stopping rule, then the assignment), ``max(1, REPEATS // 2)`` runs.
"""

import json
import sys

import numpy as np
from timing import median_seconds


def main(path, repeats):
    import coverage_control as cc
    from coverage_control.algorithms import NearOptimalCVT

    world = np.load(path)
    params = cc.Parameters()
    idf = cc.WorldIDF(params, np.ascontiguousarray(world["density"], dtype=np.float32))
    start = cc.PointVector([cc.Point2(float(x), float(y)) for x, y in world["positions"]])
    env = cc.CoverageSystem(params, idf, start)
    actions = [cc.PointVector([cc.Point2(float(x), float(y)) for x, y in step]) for step in world["actions"]]

    def steps():
        for action in actions:
            env.StepActions(action)
            env.ComputeVoronoiCells()

    result = {
        "step_ms": 1e3 * median_seconds(steps, repeats) / len(actions),
        "voronoi_ms": 1e3 * median_seconds(env.ComputeVoronoiCells, repeats),
        "near_optimal_cvt_s": median_seconds(lambda: NearOptimalCVT(params, env), max(1, repeats // 2)),
        "parameters": {"world": params.pWorldMapSize, "robots": params.pNumRobots,
                       "lloyd_tries": params.pLloydNumTries, "lloyd_iterations": params.pLloydMaxIterations},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
