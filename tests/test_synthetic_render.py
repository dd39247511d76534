"""The renderer against geometry: analytic depth of a plane and a sphere, inverse-square light,
and OpenCV's camera model on the real synthetic anatomy."""

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from endodepth.camera import Camera, fov_mask
from endodepth.geometry import invert, make_pose, transform
from endodepth.synthetic.anatomy import Anatomy, make_anatomy
from endodepth.synthetic.dataset import SyntheticOptions, subject_generators
from endodepth.synthetic.endoscope import make_endoscope
from endodepth.synthetic.render import Light, Renderer, cast, make_scene
from endodepth.synthetic.texture import Texture, make_texture
from endodepth.synthetic.trajectory import make_trajectory

CAMERA = Camera(
    width=160,
    height=144,
    fx=82.0,
    fy=81.5,
    cx=79.0,
    cy=72.5,
    distortion=(-0.28, 0.05, 0.001, -0.0005, 0.0),
    fov_centre=(79.5, 71.5),
    fov_radius=74.0,
)
FLAT = Texture(levels=(np.full((8, 8, 3), 0.5, dtype=np.float32),), texel_mm=1.0)


def mesh_anatomy(vertices: np.ndarray, triangles: np.ndarray) -> Anatomy:
    """An Anatomy around an arbitrary mesh (no centreline needed for rendering)."""
    line = np.zeros((2, 3))
    return Anatomy(
        vertices=vertices,
        triangles=triangles.astype(np.int32),
        corner_st=np.zeros((len(triangles), 3, 2)),
        s=np.array([0.0, 1.0]),
        centreline=line,
        tangent=line,
        normal=line,
        binormal=line,
        min_radius=np.ones(2),
    )


def opencv_rays(camera: Camera) -> np.ndarray:
    """Camera-frame rays (z = 1) of every raw pixel, from cv2.undistortPoints."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    xy = cv2.undistortPoints(
        pixels, camera.K, np.array(camera.distortion), R=None, P=None, criteria=criteria
    ).reshape(camera.height, camera.width, 2)
    return np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=-1)


def tilted_pose(position: np.ndarray) -> np.ndarray:
    rotation = Rotation.from_euler("xyz", [12.0, -20.0, 35.0], degrees=True).as_matrix()
    return make_pose(rotation, -rotation @ position)  # cam_from_world


def test_depth_of_a_plane_is_analytic():
    size = 200.0
    vertices = np.array(
        [[-size, -size, 30.0], [size, -size, 30.0], [size, size, 30], [-size, size, 30]]
    )
    renderer = Renderer(
        mesh_anatomy(vertices, np.array([[0, 1, 2], [0, 2, 3]])), FLAT, CAMERA, Light()
    )
    cam_from_world = tilted_pose(np.array([1.0, -2.0, 4.0]))
    depth = renderer.render(cam_from_world).depth
    world_from_cam = invert(cam_from_world)
    rays_world = opencv_rays(CAMERA) @ world_from_cam[:3, :3].T
    expected = (30.0 - world_from_cam[2, 3]) / rays_world[..., 2]
    inside = fov_mask(CAMERA)
    np.testing.assert_allclose(depth[inside], expected[inside], rtol=2e-5)
    assert (depth[~inside] == 0).all()


def test_depth_of_a_sphere_is_analytic():
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=20.0)
    renderer = Renderer(mesh_anatomy(sphere.vertices, sphere.faces), FLAT, CAMERA, Light())
    centre_cam = np.array([3.0, -2.0, 6.0])  # camera inside the sphere, off-centre
    cam_from_world = tilted_pose(-centre_cam)
    depth = renderer.render(cam_from_world).depth
    world_from_cam = invert(cam_from_world)
    rays = opencv_rays(CAMERA) @ world_from_cam[:3, :3].T
    offset = world_from_cam[:3, 3]
    a = (rays**2).sum(-1)
    b = 2.0 * rays @ offset
    c = offset @ offset - 20.0**2
    expected = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
    inside = fov_mask(CAMERA)
    np.testing.assert_allclose(depth[inside], expected[inside], rtol=2e-4)


@pytest.mark.parametrize("distance", [5.0, 12.0])
def test_point_light_at_the_camera_falls_off_with_the_square_of_the_distance(distance):
    vertices = np.array([[-90, -90, 0.0], [90, -90, 0], [90, 90, 0], [-90, 90, 0]])
    light = Light(specular=0.3, shininess=20.0)
    renderer = Renderer(
        mesh_anatomy(vertices, np.array([[0, 1, 2], [0, 2, 3]])), FLAT, CAMERA, light
    )
    camera_frame = Camera(**{**vars(CAMERA), "distortion": (0.0,) * 5, "cx": 80.0, "cy": 72.0})
    renderer = Renderer(renderer.anatomy, FLAT, camera_frame, light)
    cam_from_world = make_pose(np.eye(3), [0.0, 0.0, distance])  # looks at the plane head-on
    radiance = renderer.render(cam_from_world).radiance[72, 80]
    np.testing.assert_allclose(radiance, (0.5 + 0.3) / distance**2, rtol=1e-4)


@pytest.fixture(scope="module")
def patient1():
    rng = subject_generators(SyntheticOptions().seed, "patient1")
    anatomy = make_anatomy(rng["anatomy"])
    camera = make_endoscope(rng["endoscope"], 320, 288)
    poses = make_trajectory(rng["trajectory"], anatomy, 100, SyntheticOptions().mean_step_mm)
    texture = make_texture(rng["texture"], anatomy.length)
    return anatomy, camera, poses, Renderer(anatomy, texture, camera, Light())


def test_rendered_depth_matches_opencv_rays_on_the_anatomy(patient1):
    anatomy, camera, poses, renderer = patient1
    cam_from_world = poses[40]
    depth = renderer.render(cam_from_world).depth
    world_from_cam = invert(cam_from_world)
    rays = opencv_rays(camera).reshape(-1, 3) @ world_from_cam[:3, :3].T
    origins = np.broadcast_to(world_from_cam[:3, 3], rays.shape)
    expected = cast(make_scene(anatomy.vertices, anatomy.triangles), origins, rays)["t_hit"]
    inside = fov_mask(camera)
    expected = expected.reshape(depth.shape)[inside]
    assert np.isfinite(expected).all() and (depth[inside] > 0).all()
    np.testing.assert_allclose(depth[inside], expected, rtol=1e-4)


def test_projected_mesh_points_land_on_the_pixel_whose_ray_hits_them(patient1):
    """Triangle centroids stand for mesh points (a ray exactly through a vertex may slip through
    Embree's crack between the triangles around it)."""
    anatomy, camera, poses, renderer = patient1
    cam_from_world = poses[70]
    depth = renderer.render(cam_from_world).depth
    surface = anatomy.vertices[anatomy.triangles].mean(axis=1)
    points = transform(cam_from_world, surface)
    rvec, _ = cv2.Rodrigues(cam_from_world[:3, :3])
    uv, _ = cv2.projectPoints(
        surface, rvec, cam_from_world[:3, 3], camera.K, np.array(camera.distortion)
    )
    uv = uv.reshape(-1, 2)
    in_front = points[:, 2] > 0.5
    pixel = np.where(in_front[:, None], np.round(np.nan_to_num(uv)), -1).astype(int)
    in_image = in_front & (pixel >= 0).all(1) & (pixel < [camera.width, camera.height]).all(1)
    in_image[in_image] &= fov_mask(camera)[pixel[in_image, 1], pixel[in_image, 0]]
    z = points[in_image, 2]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    xy = cv2.undistortPoints(
        uv[in_image].reshape(-1, 1, 2), camera.K, np.array(camera.distortion), criteria=criteria
    ).reshape(-1, 2)
    world_from_cam = invert(cam_from_world)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ world_from_cam[:3, :3].T
    hit = cast(renderer.scene, np.broadcast_to(world_from_cam[:3, 3], rays.shape), rays)["t_hit"]
    # the ray through the projected point reaches the point itself or a fold in front of it
    assert np.isfinite(hit).all()
    assert (hit <= z * (1 + 1e-3)).all()  # float32 rays, grazing incidence
    seen = hit > z * (1 - 1e-3)
    assert seen.sum() > 5000
    rendered = depth[pixel[in_image, 1], pixel[in_image, 0]][seen]
    # and the pixel it lands on renders it (up to the depth change within half a pixel)
    assert (np.abs(rendered - z[seen]) < 0.03 * z[seen]).mean() > 0.97


def test_mesh_is_a_closed_cavity_in_millimetres(patient1):
    anatomy, _, _, _ = patient1
    mesh = trimesh.Trimesh(anatomy.vertices, anatomy.triangles, process=False)
    assert mesh.is_watertight
    assert len(anatomy.triangles) >= 100_000
    assert 2.5 < anatomy.min_radius[20:-20].min() and anatomy.min_radius.max() < 12.0
    assert mesh.volume < 0  # normals point into the cavity, towards the endoscope
