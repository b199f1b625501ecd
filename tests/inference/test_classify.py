"""NGSIM files as users download them, and `cidjax classify` on them.

Each variant of the file format is written here from one small scene (feet, 10 Hz) and
must give the same windows; each malformed file gives an error naming the line.
"""

import csv
import json

import numpy as np
import pytest

from cidjax.cli import main
from cidjax.errors import UserError
from cidjax.inference.bayes_filter import PROB_FLOOR
from cidjax.inference.classify import classify_windows, filter_styles, write_beliefs
from cidjax.inference.ngsim import FEET, NGSIM_COLUMNS, load_ngsim, remove_lane_flickers
from cidjax.inference.online import load_default_classifiers
from cidjax.types import Intent

# The data.gov CSV export: 25 columns, `v_length` in lower case, a Location column.
DATA_GOV = [
    *NGSIM_COLUMNS[:8],
    "v_length",
    *NGSIM_COLUMNS[9:14],
    "O_Zone",
    "D_Zone",
    "Int_ID",
    "Section_ID",
    "Direction",
    "Movement",
    *NGSIM_COLUMNS[14:],
    "Location",
]


def scene(vehicle_offset=0, x_offset_ft=0.0):
    """Rows (dicts keyed by NGSIM_COLUMNS): vehicle 1 changes lane 2 -> 1 at frame 150,
    vehicle 2 keeps lane 3, vehicles 3 and 4 keep lanes 2 and 1 (12 ft lanes)."""
    rows = []

    def track(vid, frames, lateral, along, lanes):
        for f, x, y, lane in zip(frames, lateral, along, lanes, strict=True):
            row = dict.fromkeys(NGSIM_COLUMNS, 0)
            row.update(
                Vehicle_ID=vid + vehicle_offset,
                Frame_ID=int(f),
                Total_Frames=len(frames),
                Global_Time=int(f) * 100,
                Local_X=round(float(x) + x_offset_ft, 3),
                Local_Y=round(float(y), 3),
                v_Length=15.0,
                v_Width=6.0,
                v_Class=2,
                Lane_ID=int(lane),
            )
            rows.append(row)

    frames = np.arange(100, 200)
    lateral = np.clip(18.0 - 12.0 * (frames - 140) / 20.0, 6.0, 18.0)
    track(1, frames, lateral, 3.0 * (frames - 100), np.where(lateral <= 12.0, 1, 2))
    track(2, frames, np.full(100, 30.0), 50 + 3.0 * (frames - 100), np.full(100, 3))
    long_frames = np.arange(100, 300)
    for vid, lane, lat in ((3, 2, 18.0), (4, 1, 6.0)):
        track(vid, long_frames, np.full(200, lat), 2.0 * (long_frames - 100), np.full(200, lane))
    return rows


def write_csv(path, rows, columns, *, rename=None, extra=None):
    rename = rename or {}
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([rename.get(c, c) for c in columns])
        for r in rows:
            full = {**r, **(extra or {})}
            writer.writerow([full.get(c, 0) for c in columns])
    return path


def write_txt(path, rows):
    """The original NGSIM .txt: no header, the 18 columns separated by spaces."""
    lines = ["  ".join(str(r[c]) for c in NGSIM_COLUMNS) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = write_csv(tmp_path_factory.mktemp("ng") / "ref.csv", scene(), NGSIM_COLUMNS)
    return load_ngsim(path)


def same_windows(a, b):
    np.testing.assert_allclose(a.windows, b.windows, atol=1e-5)
    np.testing.assert_array_equal(a.intent, b.intent)
    np.testing.assert_array_equal(a.vehicle_id, b.vehicle_id)
    np.testing.assert_array_equal(a.frame_id, b.frame_id)
    np.testing.assert_array_equal(a.lane_id, b.lane_id)


@pytest.mark.parametrize(
    "variant", ["data-gov", "lower-case", "headerless-txt", "required-columns-only"]
)
def test_file_variants_give_the_same_windows(tmp_path, reference, variant):
    rows = scene()
    if variant == "data-gov":
        path = write_csv(tmp_path / "f.csv", rows, DATA_GOV, extra={"Location": "us-101"})
        rows_out = load_ngsim(path)
        assert set(rows_out.location) == {"us-101"}
    elif variant == "lower-case":
        lower = {c: c.lower() for c in NGSIM_COLUMNS}
        rows_out = load_ngsim(write_csv(tmp_path / "f.csv", rows, NGSIM_COLUMNS, rename=lower))
    elif variant == "headerless-txt":
        rows_out = load_ngsim(write_txt(tmp_path / "f.txt", rows))
    else:
        cols = ["Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "Lane_ID"]
        rows_out = load_ngsim(write_csv(tmp_path / "f.csv", rows, cols))
    same_windows(rows_out, reference)


def test_windows_keep_their_lane_and_frame(reference):
    one = reference.vehicle_id == 1
    left = one & (reference.intent == Intent.LEFT_LANE_CHANGE)
    # Windows ending 1 s before the crossing at frame 150 (t = 5 s), the crossing included;
    # a 0.25 s pose between two frames keeps the nearest one (ties to even).
    np.testing.assert_array_equal(reference.frame_id[left], [140, 142, 145, 148, 150])
    np.testing.assert_array_equal(reference.lane_id[left], [2, 2, 2, 2, 1])
    assert np.all(reference.lane_id[reference.vehicle_id == 2] == 3)


def test_combined_locations_with_repeated_vehicle_ids(tmp_path, reference):
    rows = [{**r, "Location": "us-101"} for r in scene()]
    rows += [{**r, "Location": "i-80"} for r in scene(x_offset_ft=40.0)]  # other geometry
    out = load_ngsim(write_csv(tmp_path / "both.csv", rows, DATA_GOV))
    assert len(out.intent) == 2 * len(reference.intent)
    for location in ("us-101", "i-80"):
        part = out.location == location
        np.testing.assert_allclose(out.windows[part], reference.windows, atol=1e-5)
        np.testing.assert_array_equal(out.vehicle_id[part], reference.vehicle_id)


def test_metres_file_read_as_feet_is_refused_and_read_as_metres(tmp_path, reference):
    rows = [{**r, "Local_X": r["Local_X"] * FEET, "Local_Y": r["Local_Y"] * FEET} for r in scene()]
    path = write_csv(tmp_path / "metres.csv", rows, NGSIM_COLUMNS)
    with pytest.raises(UserError, match=r"looks like metres; load it with units='m'"):
        load_ngsim(path)
    same_windows(load_ngsim(path, units="m"), reference)
    feet = write_csv(tmp_path / "feet.csv", scene(), NGSIM_COLUMNS)
    with pytest.raises(UserError, match="looks like feet"):
        load_ngsim(feet, units="m")


def test_lane_flicker_is_not_two_lane_changes(tmp_path):
    lanes = np.array([3] * 30 + [2] * 5 + [3] * 30)
    smoothed, removed = remove_lane_flickers(lanes, 10)
    assert removed == 1 and np.all(smoothed == 3)
    long = np.array([3] * 30 + [2] * 15 + [3] * 30)
    assert remove_lane_flickers(long, 10)[1] == 0  # 1.5 s in lane 2: two real changes
    rows = scene()
    for r in rows:  # vehicle 2 touches lane 2 for 0.5 s
        if r["Vehicle_ID"] == 2 and 150 <= r["Frame_ID"] < 155:
            r["Lane_ID"] = 2
    out = load_ngsim(write_csv(tmp_path / "flicker.csv", rows, NGSIM_COLUMNS))
    assert out.flickers == 1
    assert np.all(out.intent[out.vehicle_id == 2] == Intent.LANE_KEEP)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"Lane_ID": 1.5}, r"bad.csv:8: column Lane_ID must hold integers"),
        ({"Lane_ID": 0}, r"bad.csv:8: Lane_ID must be >= 1"),
        ({"Local_Y": "x"}, r"bad.csv:8: column Local_Y is not a number: 'x'"),
        ({"Frame_ID": 105}, r"bad.csv:8: Vehicle_ID 1 has Frame_ID 105 twice \(first on line 7\)"),
    ],
)
def test_errors_name_the_line(tmp_path, edit, message):
    rows = scene()
    rows[6].update(edit)  # line 8 of the file (line 1 is the header)
    with pytest.raises(UserError, match=message):
        load_ngsim(write_csv(tmp_path / "bad.csv", rows, NGSIM_COLUMNS))


def test_headerless_file_with_wrong_column_count(tmp_path):
    path = tmp_path / "short.txt"
    path.write_text("1 100 3 0 6.0 0.0\n")
    with pytest.raises(UserError, match=r"short.txt:1: a file without a header must have the 18"):
        load_ngsim(path)


def test_bad_units(tmp_path):
    with pytest.raises(UserError, match=r"units must be one of \['ft', 'm'\]; got 'yd'"):
        load_ngsim(tmp_path / "any.csv", units="yd")


@pytest.fixture(scope="module")
def beliefs(reference):
    return classify_windows(reference, load_default_classifiers())


def test_beliefs_are_distributions_per_window_and_track(beliefs, reference):
    n = len(reference.intent)
    assert beliefs.intent_probs.shape == (n, 3) and beliefs.style_probs.shape == (n, 4)
    for p in (beliefs.intent_probs, beliefs.style_probs, beliefs.filtered_style):
        np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-4)
    assert beliefs.tracks == (("", 1), ("", 2), ("", 3), ("", 4))
    # The first posterior of a track is its first window's classifier output (eq. 1),
    # floored at PROB_FLOOR.
    for m in range(4):
        mine = np.flatnonzero(beliefs.track == m)
        first = mine[np.argmin(reference.t_end_s[mine])]
        phi = np.maximum(beliefs.style_probs[first], PROB_FLOOR)
        np.testing.assert_allclose(beliefs.filtered_style[first], phi / phi.sum(), atol=1e-5)
    rows = beliefs.vehicle_rows()
    assert [r["vehicle_id"] for r in rows] == [1, 2, 3, 4]
    assert sum(r["windows"] for r in rows) == n
    finals = [r["final_style"] for r in rows]
    counts = beliefs.summary()["final_style_counts"]
    assert counts == {name: finals.count(name) for name in counts}


def test_filter_follows_window_order_not_file_order(beliefs, reference):
    """Shuffling the windows changes nothing: each track is filtered in time order."""
    perm = np.random.default_rng(0).permutation(len(reference.intent))
    style = load_default_classifiers().style
    shuffled = filter_styles(
        style, beliefs.style_probs[perm], beliefs.track[perm], reference.t_end_s[perm]
    )
    np.testing.assert_allclose(shuffled, beliefs.filtered_style[perm], atol=1e-6)


def test_two_second_windows_end_where_one_second_windows_do(tmp_path, reference, beliefs):
    """`window_steps=8` builds 2 s windows whose last 4 steps are the 1 s windows ending at
    the same pose (labels included); the 1 s classifiers read those 4 steps; a window too
    short for the classifiers is refused."""
    path = write_csv(tmp_path / "f.csv", scene(), NGSIM_COLUMNS)
    long = load_ngsim(path, window_steps=8)
    assert long.windows.shape[1:] == (8, 5) and 0 < len(long.intent) < len(reference.intent)
    ends = zip(reference.vehicle_id, reference.t_end_s, strict=True)
    index = {(v, t): i for i, (v, t) in enumerate(ends)}
    same = np.asarray([index[key] for key in zip(long.vehicle_id, long.t_end_s, strict=True)])
    np.testing.assert_allclose(long.windows[:, 4:], reference.windows[same], atol=1e-6)
    np.testing.assert_array_equal(long.intent, reference.intent[same])
    on_long = classify_windows(long, load_default_classifiers())
    np.testing.assert_allclose(on_long.intent_probs, beliefs.intent_probs[same], atol=1e-6)
    short = load_ngsim(path, window_steps=3)
    with pytest.raises(UserError, match=r"the windows have 3 steps; the classifiers need 4"):
        classify_windows(short, load_default_classifiers())


def test_write_beliefs_files(beliefs, tmp_path):
    paths = write_beliefs(beliefs, tmp_path / "out", max_plot_vehicles=2)
    with paths["windows_csv"].open() as fh:
        windows = list(csv.DictReader(fh))
    assert len(windows) == len(beliefs.intent_probs)
    assert {"vehicle_id", "t_end_s", "frame_id", "lane_id", "filtered_style"} <= set(windows[0])
    data = json.loads(paths["json"].read_text())
    assert data["summary"]["tracks"] == 4 and len(data["vehicles"]) == 4
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_command_line(tmp_path, capsys):
    path = write_txt(tmp_path / "trajectories.txt", scene())
    out = tmp_path / "classified"
    assert main(["classify", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert '"tracks": 4' in printed and "beliefs.png" in printed
    assert (out / "vehicles.csv").is_file()


def test_command_line_errors(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["classify", str(tmp_path / "none.csv"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cidjax classify: error: NGSIM file not found" in err and "Traceback" not in err
    assert not out.exists()  # nothing written
