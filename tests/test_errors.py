"""Every relpose exception class is raised by a real bad input as exactly itself, is also the
matching builtin, and is the class the compiled core created (``relpose.errors`` re-exports
them; nothing is looked up by name when raising)."""

import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import relpose
from relpose import _relpose, datasets, errors

FIXTURES = Path(__file__).parent / "fixtures"
DTU_CAL = FIXTURES / "data" / "dtu_calibration" / "cal18"


def _checkpoint_without_model(tmp: Path) -> None:
    import torch

    from relpose.train.train import load_checkpoint

    torch.save([1, 2, 3], tmp / "list.pt")
    load_checkpoint(tmp / "list.pt")


def _malformed_middlebury(tmp: Path) -> None:
    (tmp / "x_par.txt").write_text("1\na.png 1 2 3\n")
    datasets.load_middlebury(tmp / "x_par.txt")


def _missing_image(tmp: Path) -> None:
    _relpose.load_image(tmp / "missing.png")


def _text_as_image(tmp: Path) -> None:
    (tmp / "hello.png").write_text("hello")
    _relpose.load_image(tmp / "hello.png")


def _malformed_pair_list(tmp: Path) -> None:
    (tmp / "pairs.json").write_text('[{"image_a": 1}')
    _relpose.read_pairs(tmp / "pairs.json")


# Each class, with a real bad input that raises it and the builtin it must also be.
CASES: dict[type[Exception], tuple[Callable[[Path], object], type[Exception]]] = {
    errors.CheckpointError: (_checkpoint_without_model, ValueError),
    errors.DatasetError: (_malformed_middlebury, ValueError),
    errors.DatasetNotFoundError: (lambda tmp: datasets.load(tmp / "nothing"), FileNotFoundError),
    errors.RelposeFileNotFoundError: (_missing_image, FileNotFoundError),
    errors.GeometryError: (lambda tmp: relpose.RelativePose([0, 0, 0, 0], [0, 0, 1]), ValueError),
    errors.MetricsError: (lambda tmp: relpose.metrics.summary(np.array([])), ValueError),
    errors.PairsError: (
        lambda tmp: datasets.load_dtu_rig(DTU_CAL).pairs(min_overlap=2.0),
        ValueError,
    ),
    errors.RecordsError: (_malformed_pair_list, ValueError),
    errors.ImageError: (_text_as_image, ValueError),
    errors.ModelError: (
        lambda tmp: relpose.Estimator(FIXTURES / "bad_models" / "wrong_input_size"),
        RuntimeError,
    ),
    errors.SynthError: (lambda tmp: _relpose.synth_pairs(0, 0, 1, family="room"), ValueError),
}


def test_every_class_has_a_case():
    named = {getattr(errors, name) for name in errors.__all__}
    # RelposeError itself is what no finer class fits (a failed write, an internal error):
    # no bad input reaches it from Python today.
    assert named - {errors.RelposeError} == set(CASES)


@pytest.mark.parametrize("cls", list(CASES), ids=lambda c: c.__name__)
def test_a_bad_input_raises_the_class(cls: type[Exception], tmp_path: Path):
    make, builtin = CASES[cls]
    with pytest.raises(cls) as e:
        make(tmp_path)
    assert type(e.value) is cls
    assert isinstance(e.value, errors.RelposeError) and isinstance(e.value, builtin)
    message = str(e.value)
    assert message and "\n" not in message


def test_classes_are_the_compiled_modules_and_pickle():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert getattr(_relpose, name) is cls
        assert cls.__module__ == "relpose.errors" and cls.__name__ == name
        assert cls.__doc__
        copy = pickle.loads(pickle.dumps(cls("a message")))
        assert type(copy) is cls and str(copy) == "a message"
    assert issubclass(errors.DatasetNotFoundError, errors.DatasetError)
    assert relpose.RelposeError is errors.RelposeError


def test_a_missing_dtu_calibration_names_the_argument_that_gives_it(tmp_path: Path):
    scan = tmp_path / "Rectified" / "scan1"
    scan.mkdir(parents=True)
    with pytest.raises(errors.DatasetNotFoundError, match=r"calib=") as e:
        datasets.load_dtu(scan)
    assert "--calib" not in str(e.value)
