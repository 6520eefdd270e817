"""``POST /v1/camera-poses``: a camera's position and orientation from points clicked in its footage.

The body carries the calibrated intrinsics (and lens), the frame size and at
least four 2D–3D points; :func:`shadowgt.pose.solve_pose` (OpenCV SQPnP, LM
refinement, RANSAC from 8 points) runs in the thread pool, so the event loop
keeps serving (a few hundred points solve in milliseconds; the count is bounded
by ``POSE_MAX_POINTS``). The answer's ``camera`` block pastes into a job.
"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, HTTPException
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.schemas import BAD_BODY, PosePublic, PoseRequest
from shadowgt.pose import PoseError, solve_pose
from shadowgt.pose_conditioning import pose_warnings

router = APIRouter(prefix="/v1/camera-poses", tags=["camera"])

RESPONSES = {**BAD_BODY, 401: {"description": "an API key is required (when the service has keys)"},
             422: {"description": "fewer than 4 points, points on one line, no pose fits, or the pose puts a point "
                                  "behind the camera: names `points`; or a field is invalid"}}


def _answer(body: PoseRequest) -> dict:
    k = body.intrinsics
    dist = body.distortion.opencv() if body.distortion is not None else None
    sol_image = np.array([p.image_px for p in body.points], dtype=float)
    sol_world = np.array([p.world_m for p in body.points], dtype=float)
    sol = solve_pose((k.fx_px, k.fy_px, k.cx_px, k.cy_px), sol_image, sol_world, distortion=dist)
    camera = {"position_m": sol.position_m.tolist(), "rotation_matrix": sol.rotation_matrix.tolist(),
              "intrinsics": k.model_dump(), "width_px": body.width_px, "height_px": body.height_px}
    if body.distortion is not None:
        camera["distortion"] = body.distortion.model_dump()
    return {
        "position_m": sol.position_m.tolist(),
        "position_sigma_m": [float(x) if x == x and abs(x) != float("inf") else None for x in sol.position_sigma_m],
        "rotation_matrix": sol.rotation_matrix.tolist(),
        "rotation_deg": sol.rotation_deg,
        "reprojection_error_px": sol.reprojection_error_px,
        "points": [{"residual_px": float(r), "inlier": bool(i)} for r, i in zip(sol.residual_px, sol.inlier)],
        "outliers": [int(i) for i in (~sol.inlier).nonzero()[0]],
        "method": "solvePnPRansac (SQPnP) + solvePnP SQPnP + solvePnPRefineLM" if sol.ransac
                  else "solvePnP SQPnP + solvePnPRefineLM",
        "camera": camera,
        "warnings": pose_warnings(sol_image[sol.inlier], sol_world[sol.inlier], position_m=sol.position_m,
                                  position_sigma_m=sol.position_sigma_m, width_px=body.width_px, height_px=body.height_px),
    }


@router.post("", response_model=PosePublic, responses=RESPONSES)
async def solve_camera_pose(body: PoseRequest, owner: CallerDep) -> dict:
    """Solve the camera's pose (world → camera R and its centre) from 2D–3D points.

    ``image_px`` are the contract's pixels (pixel centres at ``i + 0.5``), in the
    raw frame when ``distortion`` is given; ``world_m`` ENU metres. Residuals are
    reported for every point, and RANSAC's outliers (8 points or more) by index.
    """
    try:
        return await run_in_threadpool(_answer, body)
    except PoseError as e:
        raise HTTPException(status_code=422, detail=[{"type": "value_error", "loc": ["body", *e.loc], "msg": e.msg}]) from None
