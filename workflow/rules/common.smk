# Sheet loading, checks, wildcard constraints and input functions shared by all rules.

import re
from pathlib import Path, PurePosixPath

import jsonschema
import yaml
from snakemake.logging import logger
from snakemake.utils import validate

from endodepth.config_types import coerce_config_types
from endodepth.folds import fold_videos
from endodepth.learning.training_options import TrainingOptions
from endodepth.sheets import SheetError, read_sheet
from endodepth.snakemake_workarounds import list_only_changed_params
from endodepth.synthetic.dataset import subject_section
from endodepth.training_data.sfm import camera_section

SCHEMAS = Path(workflow.basedir) / "schemas"
VIDEO_FILES = ["video_file", "ct_surface", "landmarks", "truth"]
CAMERA_FILES = ["calibration", "intrinsics", "fov_mask"]


# Snakemake hands values nested in --config over as strings: typed by the schema first.
config.update(
    coerce_config_types(
        config, yaml.safe_load((SCHEMAS / "config.schema.yaml").read_text())
    )
)
validate(config, schema="../schemas/config.schema.yaml")
# Snakemake 9.27 lists every output in --list-changes params (while the bug is there).
list_only_changed_params()


def sheet_schema(name):
    return yaml.safe_load((SCHEMAS / name).read_text())


def check_files(sheet, path, columns):
    """Every file a sheet names exists (files under results/ are made by the pipeline)."""
    id_column = sheet.index.name
    for number, row in enumerate(sheet.itertuples(index=False), start=1):
        for column in columns:
            value = getattr(row, column)
            if value and not value.startswith("results/") and not Path(value).exists():
                raise SheetError(
                    f"sheet {path}, row {number} ({id_column} {getattr(row, id_column)}), "
                    f"column {column}: {value} does not exist; fix the path or remove the row"
                )


def load_camera_sheet(path):
    """Read and check the camera sheet (workflow/schemas/cameras.schema.yaml)."""
    sheet = read_sheet(path, sheet_schema("cameras.schema.yaml"), "cameras")
    for number, row in enumerate(sheet.itertuples(index=False), start=1):
        if bool(row.calibration) == bool(row.intrinsics):
            raise SheetError(
                f"sheet {path}, row {number} (camera {row.camera}), columns calibration and "
                "intrinsics: give exactly one, a checkerboard recording (with board_columns, "
                "board_rows, square_mm) or a known intrinsics file"
            )
    check_files(sheet, path, CAMERA_FILES)
    return sheet


def load_video_sheet(path, cameras):
    """Read and check the video sheet (workflow/schemas/videos.schema.yaml)."""
    sheet = read_sheet(path, sheet_schema("videos.schema.yaml"), "videos")
    for number, row in enumerate(sheet.itertuples(index=False), start=1):
        where = f"sheet {path}, row {number} (video {row.video})"
        if row.camera not in cameras.index:
            raise SheetError(
                f"{where}, column camera: {row.camera} is not in the camera sheet "
                f"{config['cameras']} (known: {sorted(cameras.index)}); add it there"
            )
        if row.end is not None and row.end <= row.start:
            raise SheetError(
                f"{where}, columns start and end: the segment [{row.start}, {row.end}) is empty; "
                "end (exclusive) must be greater than start"
            )
    check_files(sheet, path, VIDEO_FILES)
    return sheet


def check_folds(sheet, folds):
    patients = set(sheet["patient"])
    for role in ["test", "validation"]:
        unknown = sorted(set(folds[role]) - patients)
        if unknown:
            raise ValueError(
                f"config folds.{role}: patients {unknown} are not in the video sheet "
                f"{config['videos']} (known: {sorted(patients)})"
            )
    if folds["test"] and not folds["validation"]:
        raise ValueError(
            f"config folds: test patients {folds['test']} but no validation subject; the "
            "validation loss selects each fold's model: name a patient in folds.validation"
        )
    both = sorted(set(folds["test"]) & set(folds["validation"]))
    if both:
        raise ValueError(
            f"config folds: patients {both} are both test patients and validation subjects; "
            "the validation loss selects the model, so a test patient there leaks its data into "
            "the model selection: pick validation subjects that are never tested"
        )


def check_ct_columns(sheet, path):
    """A CT evaluation needs both ct_surface and landmarks: one without the other is an error."""
    for number, row in enumerate(sheet.itertuples(index=False), start=1):
        if bool(row.ct_surface) != bool(row.landmarks):
            given, missing = (
                ("ct_surface", "landmarks")
                if row.ct_surface
                else ("landmarks", "ct_surface")
            )
            raise SheetError(
                f"sheet {path}, row {number} (video {row.video}), column {missing}: the row "
                f"names a {given} file but no {missing}; the CT evaluation needs both: add "
                f"the {missing} file or remove the {given}"
            )


def warn_test_videos_without_ct(sheet, folds):
    """Say loudly which test videos get no CT evaluation (no ct_surface and landmarks)."""
    for patient in folds["test"]:
        for video in fold_videos(sheet, patient, folds["validation"]).test:
            if not sheet.loc[video, "ct_surface"]:
                logger.warning(
                    f"WARNING: test video {video} (fold_{patient}) has no ct_surface and "
                    f"landmarks in {config['videos']}: results/fold_{patient}/eval.csv will "
                    "hold no CT rows for it"
                )


DEFAULT_METHOD = "sfl+dcl"
"""The paper's method: its outputs keep the paths without a method, results/fold_{patient}/."""


def method_section(method, section):
    """Config ``section`` (training or model) with the keys that ``method`` replaces."""
    return config[section] | config["methods"][method].get(section, {})


def check_stage_options():
    """Build every options class checked beyond the schema, so a bad value stops the run now;
    each method's training and model sections too (the model's against its schema section).
    """
    model_schema = sheet_schema("config.schema.yaml")["properties"]["model"]
    for method in config["methods"]:
        try:
            TrainingOptions.from_config(method_section(method, "training"))
            jsonschema.validate(method_section(method, "model"), model_schema)
        except ValueError as error:
            raise ValueError(f"config methods.{method}: {error}") from None
        except jsonschema.ValidationError as error:
            raise ValueError(
                f"config methods.{method}.model: {error.message}"
            ) from None


def check_study(study, sheet):
    """The study's methods are defined in ``methods`` and its folds are patients of the sheet;
    checked only when the study is asked for, since other targets do not need the section.
    """
    known = sorted(config["methods"])
    unknown = sorted(set(study.get("methods", [])) - set(known))
    if unknown:
        raise ValueError(
            f"config study.methods: {unknown} not defined; known methods (config `methods`): "
            f"{known}"
        )
    patients = set(sheet["patient"])
    folds = study.get("folds", [])
    wrong = sorted(set(folds) - patients)
    if wrong:
        raise ValueError(
            f"config study.folds: patients {wrong} are not in the video sheet {config['videos']} "
            f"(known: {sorted(patients)})"
        )
    unknown = sorted(set(study.get("seeds", {})) - set(known))
    if unknown:
        raise ValueError(
            f"config study.seeds: {unknown} not defined; known methods: {known}"
        )
    compared = {m for pair in study.get("comparisons", []) for m in pair}
    outside = sorted(compared - set(study.get("methods", [])))
    if outside:
        raise ValueError(
            f"config study.comparisons: {outside} not in study.methods {study.get('methods')}"
        )
    if study.get("figure_fold") not in folds:
        raise ValueError(
            f"config study.figure_fold: {study.get('figure_fold')!r} is not one of study.folds "
            f"{folds}"
        )


cameras = load_camera_sheet(config["cameras"])
videos = load_video_sheet(config["videos"], cameras)
check_folds(videos, config["folds"])
check_ct_columns(videos, config["videos"])
warn_test_videos_without_ct(videos, config["folds"])
check_stage_options()


def method_dir(method, seed=0):
    """A run's part of a fold's paths (the ``{method}`` wildcard): the method's, empty for the
    paper's method, else a slash and the method's name (results/fold_patient4/sfl/...), then
    the seed's, empty for seed 0, else /seed<k> (results/fold_patient4/sfl/seed1/...).
    """
    parts = [] if method == DEFAULT_METHOD else [method]
    parts += [f"seed{seed}"] if seed else []
    if not parts:
        return ""
    return str(PurePosixPath("/", *parts))


SEED_PART = re.compile(r"[/]seed([1-9][0-9]*)$")


def method_of(wildcards):
    """The method named by the ``{method}`` wildcard."""
    return SEED_PART.sub("", wildcards.method).removeprefix("/") or DEFAULT_METHOD


def seed_of(wildcards):
    """The seed k named by the ``{method}`` wildcard (0 without a seed part); the run trains
    with ``training.seed + k``."""
    match = SEED_PART.search(wildcards.method)
    return int(match.group(1)) if match else 0


def training_section(wildcards):
    """The run's ``training`` section: its method's, with the seed of its seed part."""
    section = method_section(method_of(wildcards), "training")
    return section | {"seed": section["seed"] + seed_of(wildcards)}


def train_threads(wildcards):
    """Threads of a training: 2, or ``study.train_threads`` for the runs of a study (every
    training of a study on the same thread count, docs/protocol.md)."""
    return study_section("train_threads") if wildcards.study else 2


OTHER_METHODS = [re.escape(m) for m in config["methods"] if m != DEFAULT_METHOD]
METHOD_PART = f"(?:/(?:{'|'.join(OTHER_METHODS)}))?" if OTHER_METHODS else ""


wildcard_constraints:
    method=f"{METHOD_PART}(?:[/]seed[1-9][0-9]*)?",
    study="(?:[A-Za-z0-9_-]+/)?",
    video="|".join(videos.index),
    camera="|".join(cameras.index),
    patient="|".join(videos["patient"].unique()),
    subject="[A-Za-z0-9_-]+",


def synthetic_section(wildcards):
    """Config ``synthetic`` as it applies to the subject (its ``subjects`` entry laid over)."""
    return subject_section(config["synthetic"], wildcards.subject)


def video_row(wildcards):
    return videos.loc[wildcards.video]


def camera_calibration_inputs(wildcards):
    """The calibrate rule's input: the camera's intrinsics file or checkerboard recording."""
    row = cameras.loc[wildcards.camera]
    if row["intrinsics"]:
        return {"intrinsics": row["intrinsics"]}
    return {"recording": row["calibration"]}


def camera_board(wildcards):
    """The camera's checkerboard (None for known intrinsics)."""
    row = cameras.loc[wildcards.camera]
    if row["intrinsics"]:
        return None
    columns, rows = int(row["board_columns"]), int(row["board_rows"])
    return {"columns": columns, "rows": rows, "square_mm": float(row["square_mm"])}


def undistort_inputs(wildcards):
    """The undistort rule's input: the video, its camera's calibration and mask if given."""
    row = video_row(wildcards)
    inputs = {"video": row["video_file"], "calibration": video_calibration(wildcards)}
    mask = cameras.loc[row["camera"], "fov_mask"]
    if mask:
        inputs["fov_mask"] = mask
    return inputs


def undistort_section(wildcards):
    """Config ``undistort`` with the camera's own ``processing_width`` where its row sets one."""
    width = cameras.loc[video_row(wildcards)["camera"], "processing_width"]
    if width is None:
        return config["undistort"]
    return config["undistort"] | {"processing_width": width}


def sfm_section(wildcards):
    """Config ``sfm`` with the camera's own SfM options where its row sets them."""
    return camera_section(config["sfm"], cameras.loc[video_row(wildcards)["camera"]])


def video_segment(wildcards):
    """The video's segment: source indices start (inclusive), end (exclusive or None), stride."""
    row = video_row(wildcards)
    end = None if row["end"] is None else int(row["end"])
    return {"start": int(row["start"]), "end": end, "stride": int(row["stride"])}


def video_calibration(wildcards):
    return f"results/cameras/{video_row(wildcards)['camera']}/calibration.json"


def fold_of(patient):
    """Training, validation and test videos of the fold of test patient ``patient``."""
    return fold_videos(videos, patient, config["folds"]["validation"])


def sparse_folders(video_ids):
    return [f"results/videos/{video}/sparse" for video in video_ids]


def fold_training_sparse(wildcards):
    return sparse_folders(fold_of(wildcards.patient).training)


def fold_validation_sparse(wildcards):
    return sparse_folders(fold_of(wildcards.patient).validation)


def final_targets():
    """Every fold's evaluation and the report; without folds, every video's training data and
    SfM figure."""
    if not config["folds"]["test"]:
        files = ["sparse_stats.tsv", "sfm_figure.png"]
        return [f"results/videos/{v}/{f}" for v in videos.index for f in files]
    evaluations = [f"results/fold_{p}/eval.csv" for p in config["folds"]["test"]]
    return evaluations + ["results/report/report.md"]


def has(video, column):
    return bool(videos.loc[video, column])


def fold_evaluations(wildcards):
    """Per-video evaluation tables of a fold: SfM always, dense truth and CT where available."""
    tables = []
    fold = f"results/{wildcards.study}fold_{wildcards.patient}{wildcards.method}"
    for video in fold_of(wildcards.patient).test:
        prefix = f"{fold}/eval/{video}"
        tables.append(f"{prefix}.sfm.parquet")
        if has(video, "truth"):
            tables.append(f"{prefix}.dense_truth.parquet")
        if has(video, "ct_surface") and has(video, "landmarks"):
            tables.append(f"{prefix}.ct.parquet")
    return tables


def fusion_metrics(patient, study=""):
    """Fusion metrics of a fold's test videos that have a CT surface and landmarks (``study``:
    the fold's tree, "" or a study's name and a slash)."""
    return [
        f"results/{study}fold_{patient}/fusion/{video}/metrics.csv"
        for video in fold_of(patient).test
        if has(video, "ct_surface") and has(video, "landmarks")
    ]


def fold_fusions(wildcards):
    return fusion_metrics(wildcards.patient, wildcards.study)


def sheet_file(column):
    """Input function: the sheet's file in ``column`` for the video of the wildcards."""

    def input_file(wildcards):
        return videos.loc[wildcards.video, column]

    return input_file


def optional_truth(wildcards):
    return (
        [videos.loc[wildcards.video, "truth"]] if has(wildcards.video, "truth") else []
    )


def qualitative_video(patient):
    """The fold's first test video: the one the report shows."""
    return fold_of(patient).test[0]


def fold_members():
    """Videos in some fold of the config (not the inference-only ones outside the folds)."""
    members = set()
    for patient in config["folds"]["test"]:
        fold = fold_of(patient)
        members |= set(fold.training + fold.validation + fold.test)
    return [video for video in videos.index if video in members]


def report_inputs(wildcards):
    folds = config["folds"]["test"]
    inputs = {
        "summaries": [f"results/fold_{p}/eval.csv" for p in folds],
        "per_frame": [f"results/fold_{p}/eval_per_frame.parquet" for p in folds],
        "curves": [f"results/fold_{p}/training_curves.csv" for p in folds],
        "predictions": [
            f"results/fold_{p}/predictions/{qualitative_video(p)}.npz" for p in folds
        ],
        "sparse": [f"results/videos/{qualitative_video(p)}/sparse" for p in folds],
        "calibrations": [
            f"results/cameras/{camera}/calibration.json"
            for camera in videos["camera"].unique()
        ],
        "sfm_quality": [f"results/videos/{v}/sfm_quality.tsv" for v in fold_members()],
        "sfm_figures": [f"results/videos/{v}/sfm_figure.png" for v in fold_members()],
        "sparse_stats": [
            f"results/videos/{v}/sparse_stats.tsv" for v in fold_members()
        ],
        "fusions": [f"results/fold_{p}/fusion.csv" for p in folds if fusion_metrics(p)],
    }
    for p in folds:
        video = qualitative_video(p)
        if has(video, "ct_surface") and has(video, "landmarks"):
            inputs[f"ct_clouds_{p}"] = f"results/fold_{p}/eval/{video}.ct_clouds.npz"
            inputs[f"ct_surface_{p}"] = videos.loc[video, "ct_surface"]
        if has(video, "truth"):
            inputs[f"truth_{p}"] = videos.loc[video, "truth"]
    return inputs


def study_section(key=None):
    """The config's optional ``study`` section (or its ``key``), read when the rule runs."""
    if "study" not in config:
        raise ValueError(
            "config: the rule `study` needs a `study` section (folds, methods, figure_fold; "
            "see config/config.yaml)"
        )
    return config["study"] if key is None else config["study"][key]


def study_param(key):
    """Params function: ``study.<key>`` of the config."""

    def value(wildcards):
        return study_section(key)

    return value


def sfm_reference_videos():
    """(patient, video) of each study fold's test videos with synthetic truth: Table I's
    ``sfm`` row scores their sparse SfM depth."""
    return [
        (p, v)
        for p in study_section("folds")
        for v in fold_of(p).test
        if has(v, "truth")
    ]


def sfm_reference_folds(wildcards):
    """Params function: the patient of each file of the study's ``sfm_reference`` input."""
    return [p for p, _ in sfm_reference_videos()]


STUDY_NAME = config.get("study", {}).get("name", "study")
"""The study's folder under results/: its runs (results/<name>/fold_<p>/...) and tables."""


def study_tree():
    """The ``{study}`` wildcard's value of the study's runs."""
    return f"{STUDY_NAME}/"


def study_runs():
    """(fold patient, method, seed) of every run of the study: each method of
    ``study.methods`` on each fold of ``study.folds`` with seeds 0 .. ``study.seeds[method]``
    - 1 (1 seed for a method not named there)."""
    seeds = study_section().get("seeds", {})
    return [
        (p, m, k)
        for p in study_section("folds")
        for m in study_section("methods")
        for k in range(seeds.get(m, 1))
    ]


def study_run_param(wildcards):
    """Params function: [fold patient, method, seed] of each file of the ``per_frame`` input."""
    return [list(run) for run in study_runs()]


def fused_folds():
    """The study folds whose test videos are fused (the ``fuse`` jobs fuse the default
    method's depths, seed 0): every fold with a CT test video, if the study has that method.
    """
    if DEFAULT_METHOD not in study_section("methods"):
        return []
    return [p for p in study_section("folds") if fusion_metrics(p, study_tree())]


def study_fused_method(wildcards):
    """Params function: the method the study's fused models come from (None: not fused)."""
    return DEFAULT_METHOD if DEFAULT_METHOD in study_section("methods") else None


def study_inputs(wildcards):
    """Per-frame tables of every run of the study (:func:`study_runs`) and the SfM reference of
    each test video with truth (Table I); the paper method's eval.csv and training curves per
    fold, seed 0 (Fig. 4a); the figure fold's first test video per method, seed 0 (Fig. 3).
    """
    study = study_section()
    check_study(study, videos)
    folds, methods, patient = study["folds"], study["methods"], study["figure_fold"]
    paper = methods[0]
    video = qualitative_video(patient)
    tree = f"results/{study_tree()}"
    inputs = {
        "per_frame": [
            f"{tree}fold_{p}{method_dir(m, k)}/eval_per_frame.parquet"
            for p, m, k in study_runs()
        ],
        "summaries": [f"{tree}fold_{p}{method_dir(paper)}/eval.csv" for p in folds],
        "curves": [
            f"{tree}fold_{p}{method_dir(paper)}/training_curves.csv" for p in folds
        ],
        "predictions": [
            f"{tree}fold_{patient}{method_dir(m)}/predictions/{video}.npz"
            for m in methods
        ],
        "sparse": f"results/videos/{video}/sparse",
        "sfm_reference": [
            f"results/sfm_reference/{v}.parquet" for _, v in sfm_reference_videos()
        ],
        "fusions": [f"{tree}fold_{p}/fusion.csv" for p in fused_folds()],
    }
    if has(video, "ct_surface") and has(video, "landmarks"):
        inputs["ct_clouds"] = [
            f"{tree}fold_{patient}{method_dir(m)}/eval/{video}.ct_clouds.npz"
            for m in methods
        ]
        inputs["ct_surface"] = videos.loc[video, "ct_surface"]
    return inputs
