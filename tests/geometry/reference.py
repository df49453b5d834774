"""Float64 numpy reference implementations and analytic scenes for the geometry tests."""

import numpy as np


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose(rot, trans):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, trans
    return t


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """cam_to_base of an OpenCV camera at `eye` looking at `target` (+z forward, +y down)."""
    eye, target, up = (np.asarray(x, np.float64) for x in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pose(np.stack([x, y, z], axis=1), eye)


def intrinsics(f, cx, cy, skew=0.0):
    return np.array([[f, skew, cx], [0, f, cy], [0, 0, 1.0]])


def unproject(depth, k):
    h, w = depth.shape
    v, u = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    pix = np.stack([u, v, np.ones_like(u)], -1)
    return depth[..., None] * (pix @ np.linalg.inv(k).T)


def pixel_rays(k, cam_to_base, h, w):
    """Base-frame (origin [3], unit directions [H, W, 3]) and the z-component scale of each ray."""
    dirs_cam = unproject(np.ones((h, w)), k)  # z = 1
    dirs = dirs_cam @ cam_to_base[:3, :3].T
    norm = np.linalg.norm(dirs, axis=-1, keepdims=True)
    return cam_to_base[:3, 3], dirs / norm, norm[..., 0]


def render_depth(k, cam_to_base, h, w, plane_z, sphere_center, sphere_radius):
    """Analytic z-depth of the scene {plane z = plane_z} U {sphere}, as seen by the camera (float64)."""
    origin, d, zscale = pixel_rays(k, cam_to_base, h, w)
    t_plane = np.where(np.abs(d[..., 2]) > 1e-12, (plane_z - origin[2]) / d[..., 2], np.inf)
    t_plane = np.where(t_plane > 0, t_plane, np.inf)
    oc = origin - np.asarray(sphere_center)
    b = d @ oc
    c = oc @ oc - sphere_radius**2
    disc = b * b - c
    t_sphere = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_sphere = np.where(t_sphere > 0, t_sphere, np.inf)
    t = np.minimum(t_plane, t_sphere)
    depth = t / zscale  # ray length -> z-depth (the camera-frame ray has z = 1 per unit of zscale)
    return np.where(np.isfinite(depth), depth, 0.0)
