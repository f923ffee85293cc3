"""Builds tests/fixtures/data/colmap_strecha: a real COLMAP reconstruction of the three
Strecha fountain-P11 views in tests/fixtures/data/strecha_mini (384x256), made by pycolmap's
own pipeline (SIFT, exhaustive matching, incremental mapping; SIMPLE_RADIAL camera per image),
written by pycolmap in both forms: ``sparse/0`` as text (cameras.txt, images.txt, points3D.txt)
and ``sparse/1`` as binary (cameras.bin, images.bin, points3D.bin): the same model twice, not two
models. The images are copied to ``images/`` (COLMAP's project layout).

COLMAP fixes the scale and the world frame arbitrarily, so the tests compare relative rotations
(and translation directions) with the Strecha ground truth, not the poses themselves.

    .venv/bin/python -m pip install --no-deps pycolmap==4.2.1   # into your own venv
    OMP_NUM_THREADS=1 .venv/bin/python scripts/make_colmap_fixture.py
"""

import shutil
import sys
import tempfile
from pathlib import Path

import pycolmap

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT / "tests/fixtures/data/strecha_mini/images"
OUT = ROOT / "tests/fixtures/data/colmap_strecha"


def main() -> int:
    images = OUT / "images"
    images.mkdir(parents=True, exist_ok=True)
    for p in sorted(SOURCE.glob("*.jpg")):
        shutil.copyfile(p, images / p.name)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "database.db"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = 1
        extraction.use_gpu = False
        extraction.sift.max_num_features = 1500
        pycolmap.extract_features(
            db,
            images,
            camera_mode=pycolmap.CameraMode.PER_IMAGE,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
        pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
        options = pycolmap.IncrementalPipelineOptions()
        options.num_threads = 1
        models = pycolmap.incremental_mapping(db, images, Path(tmp) / "sparse", options=options)
        if not models:
            print("COLMAP reconstructed nothing", file=sys.stderr)
            return 1
        rec = max(models.values(), key=lambda r: r.num_reg_images())
        print(rec.summary())
        for form, folder in (("text", OUT / "sparse/0"), ("bin", OUT / "sparse/1")):
            folder.mkdir(parents=True, exist_ok=True)
            if form == "text":
                rec.write_text(folder)
            else:
                rec.write_binary(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
