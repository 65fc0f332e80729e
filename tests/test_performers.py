"""Performers as data: MakeHuman macro shapes, the rig refitted to them, COCO-17 truth on the
mesh, the performers file's errors, and ``mocapbench performers``."""

import gzip
import json
import pickle
import re
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from bench.body.human import REGIONS, anny_data_dir, build_human, load_human, read_obj
from bench.body.keypoints import (
    COCO_KEYPOINTS,
    COCO_NPZ,
    coco_keypoints_m,
    coco_pth_path,
    coco_weights,
    read_torch_zip,
)
from bench.body.performer import (
    HUMAN_PART_ID,
    HumanModel,
    filmed_coco_keypoints,
    filmed_joints,
    filmed_motion,
    make_body,
)
from bench.body.performers import (
    BASE_PERFORMER,
    PerformerError,
    load_performer,
    load_performers,
    measured_height_m,
    performer_body,
)
from bench.body.shape import MacroShape, read_target, shaped_obj_vertices_m, target_weights, targets_dir
from bench.motion.canonical import CANONICAL_JOINTS, canonical_skeleton, to_canonical
from bench.motion.deepmimic import clip_paths, read_deepmimic

try:  # anny's data only: importing anny itself pulls in torch
    anny_data_dir()
except FileNotFoundError as exc:
    pytest.skip(str(exc), allow_module_level=True)

J = {name: k for k, name in enumerate(CANONICAL_JOINTS)}


def _walk():
    return to_canonical(read_deepmimic(clip_paths()["walk"]))


# ---------------------------------------------------------------- shapes


def test_macro_weights_follow_makehuman():
    w = target_weights(MacroShape(gender=0.25, age=0.5, muscle=0.5, weight=0.5, height=0.5, proportions=0.5))
    # young average: only the race targets move the mesh, a third of each race, 3/4 female
    assert w == pytest.approx(
        {
            **{f"{r}-female-young.target.gz": 0.75 / 3 for r in ("african", "asian", "caucasian")},
            **{f"{r}-male-young.target.gz": 0.25 / 3 for r in ("african", "asian", "caucasian")},
            "universal-female-young-averagemuscle-averageweight.target.gz": 0.75,
            "universal-male-young-averagemuscle-averageweight.target.gz": 0.25,
        }
    )
    w = target_weights(MacroShape(gender=1.0, muscle=0.75, weight=0.2, height=0.8, proportions=0.1, asian=0.0))
    assert w["universal-male-young-maxmuscle-minweight.target.gz"] == pytest.approx(0.5 * 0.6)
    assert w["height/male-young-averagemuscle-averageweight-maxheight.target.gz"] == pytest.approx(0.5 * 0.4 * 0.6)
    assert w["proportions/male-young-maxmuscle-minweight-uncommonproportions.target.gz"] == pytest.approx(
        0.5 * 0.6 * 0.8
    )
    assert not any(k.startswith("asian-") or "female" in k or "minheight" in k for k in w)
    assert all((targets_dir() / k).is_file() for k in w)  # every weighted target exists


def test_a_target_file_reads_as_index_and_offset_lines():
    path = targets_dir() / "height" / "male-young-averagemuscle-averageweight-maxheight.target.gz"
    idx, offsets_m = read_target(path)
    first = gzip.open(path, "rt").read().split("\n")
    first = next(line for line in first if line and not line.startswith("#")).split()
    assert idx[0] == int(first[0])
    np.testing.assert_allclose(offsets_m[0], np.array(first[1:], dtype=float) * 0.1)  # decimetres -> m
    assert idx.max() < read_obj().vertices_m.shape[0]


def test_shaping_keeps_the_mesh_sound_and_height_makes_it_taller():
    base = load_human()
    short = build_human(shaped_obj_vertices_m(MacroShape(gender=1.0, height=0.4)))
    tall = build_human(shaped_obj_vertices_m(MacroShape(gender=1.0, height=0.6)))
    for body in (short, tall):
        assert np.all(np.isfinite(body.rest_vertices_m)) and np.all(np.isfinite(body.rest_heads_m))
        assert body.rest_vertices_m.shape == base.rest_vertices_m.shape
        np.testing.assert_array_equal(body.faces, base.faces)
        np.testing.assert_array_equal(body.region, base.region)
        assert body.rest_vertices_m[:, 1].min() == pytest.approx(0.0, abs=1e-12)  # soles on the floor
        # triangles stay triangles: no face collapses to zero area
        a, b, c = (body.rest_vertices_m[body.faces[:, k]] for k in range(3))
        assert np.linalg.norm(np.cross(b - a, c - a), axis=1).min() > 1e-10
    assert tall.height_m > short.height_m + 0.2  # 0.1 of MakeHuman's height is ~14 cm


def test_a_taller_performer_has_a_longer_femur_and_the_truth_follows_the_shape():
    by_height = sorted(load_performers(), key=measured_height_m)
    short = next(p for p in by_height if 1.55 <= measured_height_m(p) <= 1.65)
    tall = next(p for p in by_height if measured_height_m(p) >= 1.88)

    def femur(p):
        j = performer_body(p).rest_canonical_joints()
        return np.linalg.norm(j[J["left_hip"]] - j[J["left_knee"]])

    assert femur(tall) > femur(short) * 1.1
    # the posed truth has the performer's bone lengths and the clip's directions
    walk = _walk()
    times = walk.times_s[:5]
    truth = {p.name: filmed_joints(walk, "human", times, performer=p.name) for p in (short, tall)}
    shin = {k: np.linalg.norm(v[:, J["left_knee"]] - v[:, J["left_ankle"]], axis=1) for k, v in truth.items()}
    assert np.all(shin[tall.name] > shin[short.name] * 1.1)
    dirs = {k: v[:, J["left_knee"]] - v[:, J["left_hip"]] for k, v in truth.items()}
    dirs = {k: d / np.linalg.norm(d, axis=1, keepdims=True) for k, d in dirs.items()}
    np.testing.assert_allclose(dirs[tall.name], dirs[short.name], atol=1e-9)  # thigh direction: the clip's
    _, joints = performer_body(tall).pose_from_motion(walk, times)
    np.testing.assert_array_equal(joints, truth[tall.name])  # the truth is the skinned rig's
    filmed = {p.name: filmed_motion(walk, "human", performer=p.name) for p in (short, tall)}
    assert filmed[tall.name].source["performer"] == tall.name
    rest_height = {k: float(np.ptp(m.skeleton.rest_positions_m()[:, 1])) for k, m in filmed.items()}
    assert rest_height[tall.name] > rest_height[short.name] + 0.2
    assert tall.key_dict() != short.key_dict() and json.dumps(tall.key_dict())


def test_the_base_performer_is_the_unshaped_body():
    base = load_performer(BASE_PERFORMER)
    assert base.shape is None
    assert performer_body(base) is load_human()
    walk = _walk()
    np.testing.assert_array_equal(
        filmed_joints(walk, "human", walk.times_s[:3], performer=BASE_PERFORMER),
        filmed_joints(walk, "human", walk.times_s[:3]),
    )
    model = make_body("human", canonical_skeleton(), albedo="grey", marker_radius_factor=1.0, performer="base")
    np.testing.assert_array_equal(model.vertex_rgb, load_human().vertex_colors("light-blue"))  # its own albedo
    with pytest.raises(ValueError, match="performer"):
        make_body("capsules+markers", canonical_skeleton(), albedo="grey", marker_radius_factor=1.0, performer="ana")


# ---------------------------------------------------------------- the performers file


def test_the_cast_spans_sexes_heights_masses_and_skin_tones():
    cast = load_performers()
    assert len(cast) >= 6
    shaped = [p for p in cast if p.shape is not None]
    assert {p.shape.gender for p in shaped} >= {0.0, 1.0}
    heights = [measured_height_m(p) for p in cast]
    assert max(heights) - min(heights) >= 0.25
    assert max(p.shape.weight for p in shaped) - min(p.shape.weight for p in shaped) >= 0.4
    assert len({p.albedo["skin"] for p in cast}) >= 3
    assert all(set(p.albedo) == set(REGIONS) for p in cast)


@pytest.mark.parametrize(
    "text, field",
    [
        ("[[performer]]\nname = 'a'\ndescription = 'x'\nshape = 'base-mesh'\n", "performer[0].albedo_rgb"),
        ("[[performer]]\nname = 'a'\ndescription = 'x'\nshape = {height = 1.5}\nalbedo_rgb = {}\n", "height"),
        ("[[performer]]\nname = 'a'\ndescription = 'x'\nshape = {tallness = 0.5}\nalbedo_rgb = {}\n", "tallness"),
        ("[[performer]]\nname = 'A b'\ndescription = 'x'\nshape = 'base-mesh'\nalbedo_rgb = {}\n", "name"),
        ("performer = 3\n", "performer"),
        ("[[performer]\n", "not valid TOML"),
    ],
)
def test_a_bad_performers_file_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "performers.toml"
    path.write_text(text)
    with pytest.raises(PerformerError, match=re.escape(field)) as err:
        load_performers(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_bad_albedo_names_the_region(tmp_path):
    rgb = "skin = [0.5, 0.4, 0.3]\nshirt = [0.1, 0.1, 1.2]\ntrousers = [0, 0, 0]\nshoes = [0, 0, 0]\neyes = [0, 0, 0]\n"
    path = tmp_path / "p.toml"
    path.write_text(f"[[performer]]\nname = 'a'\ndescription = 'x'\nshape = 'base-mesh'\n[performer.albedo_rgb]\n{rgb}")
    with pytest.raises(PerformerError, match=r"performer\[0\]\.albedo_rgb\.shirt: must lie in \[0, 1\]"):
        load_performers(path)
    with pytest.raises(PerformerError, match="no performer 'nobody'"):
        load_performer("nobody")


def test_the_cli_reports_a_bad_file_in_one_line(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[[performer]]\nname = 'a'\n")
    r = subprocess.run(
        [sys.executable, "-m", "bench.cli", "performers", "--file", str(path)], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "performer[0].description: missing" in r.stderr, r.stderr


# ---------------------------------------------------------------- COCO-17


def test_the_torch_zip_reader_matches_the_raw_storage_and_refuses_other_classes(tmp_path):
    state = read_torch_zip(coco_pth_path())
    assert list(state)[:17] == list(COCO_KEYPOINTS)  # then COCO-WholeBody's six foot points
    with zipfile.ZipFile(coco_pth_path()) as z:
        raw = np.frombuffer(z.read("results/data/0"), dtype="<f4")  # storage '0' is the nose's
    np.testing.assert_array_equal(state["nose"], raw)
    # a pickle naming anything but tensors is refused, not run
    evil = tmp_path / "evil.pth"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("evil/data.pkl", pickle.dumps({"x": subprocess.Popen}, protocol=2))
    with pytest.raises(pickle.UnpicklingError, match="refusing .*Popen"):
        read_torch_zip(evil)


def test_coco_weights_cover_the_rendered_mesh_in_its_vertex_order():
    assert COCO_NPZ.is_file(), "make converts coco.pth (python -m bench.body.keypoints)"
    for name in ("base", "marcus", "mei"):
        body = performer_body(name)
        w = coco_weights(body)
        assert w.shape == (17, body.num_vertices)
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-4)
        k = coco_keypoints_m(body, body.rest_vertices_m)
        j = body.rest_canonical_joints()
        # the limb keypoints sit at the rig's joints (a different vertex order would scatter them)
        d = np.array([np.linalg.norm(k[COCO_KEYPOINTS.index(c)] - j[J[c]]) for c in COCO_KEYPOINTS[5:]])
        assert d.max() < 0.06, (name, d)
        assert np.all(k[[1, 3, 5, 7, 9, 11, 13, 15], 0] > 0) and np.all(k[[2, 4, 6, 8, 10, 12, 14, 16], 0] < 0)
        assert k[0, 2] > j[J["head"], 2] + 0.05  # the nose is in front of the head


def test_coco_keypoints_of_a_rendered_frame_fall_inside_the_silhouette():
    from bench.camera import Camera
    from bench.config import load_scene
    from bench.render.raster_backend import RasterRenderer

    walk = _walk()
    t = walk.times_s[[10]]
    model = HumanModel(performer_body("marcus"), albedo=load_performer("marcus").albedo)
    pose = model.poses_at(walk, t)[0]
    coco = filmed_coco_keypoints(walk, t, performer="marcus")[0]
    np.testing.assert_allclose(coco, coco_keypoints_m(model.human, pose[: model.num_vertices]))
    pelvis = pose[model.num_vertices]
    w, h = 160, 120
    K = np.array([[150.0, 0, w / 2], [0, 150.0, h / 2], [0, 0, 1]])
    cam = Camera.look_at("c", pelvis + np.array([2.5, 0.2, 3.0]), pelvis, K, w, h)
    renderer = RasterRenderer(cam, model, scene=load_scene())
    try:
        out = renderer.render(pose)
    finally:
        renderer.close()
    uv = np.round(cam.project(coco)).astype(int)
    assert np.all((uv >= 0) & (uv < [w, h]))
    silhouette = binary_dilation(out.part_id == HUMAN_PART_ID, iterations=1)
    assert silhouette[uv[:, 1], uv[:, 0]].all()


# ---------------------------------------------------------------- the command


@pytest.mark.slow
def test_the_performers_command_lists_and_draws_the_cast(tmp_path):
    from PIL import Image

    r = subprocess.run([sys.executable, "-m", "bench.cli", "performers"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = r.stdout.strip().splitlines()[1:]
    assert len(rows) == len(load_performers()) >= 6
    heights = [float(row.split()[1]) for row in rows]
    assert max(heights) - min(heights) >= 0.25
    assert rows[0].split()[0] == "base" and "base mesh" in rows[0]
    sheet = tmp_path / "sheet.png"
    r = subprocess.run(
        [sys.executable, "-m", "bench.cli", "performers", "--sheet", str(sheet), "--tile", "64x96"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    from bench.cli.performers import LABEL_PX

    image = np.asarray(Image.open(sheet).convert("RGB"))
    assert image.shape == (96 + LABEL_PX, 64 * len(rows), 3)
    # each tile shows a body: its middle column differs from the plain background above the head
    tiles = image[:96].reshape(96, len(rows), 64, 3)
    assert np.all(tiles[40:80, :, 28:36].std(axis=(0, 2)).max(axis=-1) > 5)
