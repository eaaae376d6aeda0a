"""The loader's form of RoboBEV's nuScenes-C: a stream hook that corrupts the stored image, as the export does.

`rctad corrupt export --type Fog --severity mid` corrupts each stored (e.g. 1600 x 900) camera image
at RoboBEV's parameters and writes it as a JPEG (`rctad.corruptions.export`); `rctad eval --images-from`
then decodes that file and resizes it like any other. `StoredImageCorruption` does the same steps in
the stream, without a file: per camera of a frame it decodes the stored image at full size, applies
`corruptions.delivery.NuScenesCTarget` (the export's own code: its per-image seed
`SeedSequence([4, seed, crc32(scene), frame, camera])`, Camera Crash's cameras, Frame Lost's draw),
and for a changed image encodes the export's JPEG bytes (`export.encode_jpeg`, quality 95), decodes
them with the loader's libjpeg reduction and applies the loader's resize and crop
(`images.ImageTransform`). A camera the corruption leaves unchanged (the export links it to the
dataroot's file) keeps the clean network-size image it was handed. So the images, and the flags,
equal those of `--images-from` on the exported folder with the same seed (tests/evaluation/test_nuscenes_c_loader.py).

The clean images come from the process's decoded-image cache (`image_cache`); corrupted images are
new arrays made here and never enter it, so the cache holds clean images only.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rctad.data.images import ImageTransform, decode_jpeg, read_jpeg
from rctad.data.records import SampleRecord
from rctad.errors import UserError


class StoredImageCorruption:
    """Stream hook (`rctad.data.corrupt`) applying one `NuScenesCLevel` to the stored images."""

    def __init__(self, level, records: list[SampleRecord], dataroot: str | Path):
        from rctad.corruptions.delivery import NuScenesCTarget
        self.target = NuScenesCTarget(level.type, level.level, level.seed)
        self.root = Path(dataroot)
        self.num_frames: dict[str, int] = {}   # frames per scene (its last index + 1)
        for r in records:
            self.num_frames[r.scene_name] = max(self.num_frames.get(r.scene_name, 0), r.index_in_scene + 1)

    def __call__(self, images, record: SampleRecord, frame_index: int, previous):
        scene, n = record.scene_name, self.num_frames[record.scene_name]
        if not self.target.any_corrupted(scene, frame_index, n):
            return images, [False] * len(images)
        tf = ImageTransform(tuple(record.image_hw), tuple(images[0].shape[:2]))
        stored = [read_jpeg(self.root / p) for p in record.cam_paths]        # 6 x (H0, W0, 3) uint8
        out, flags, _ = self.target.deliver(stored, scene, frame_index, n, None)
        delivered = [self._as_loaded(image, tf, record.cam_paths[cam]) if changed else images[cam]
                     for cam, (image, changed) in enumerate(zip(out, flags))]
        return delivered, flags

    @staticmethod
    def _as_loaded(image: np.ndarray, tf: ImageTransform, path: str) -> np.ndarray:
        """A corrupted stored-size image as the loader would read its exported JPEG. (H, W, 3) uint8"""
        from rctad.corruptions.export import encode_jpeg
        data = np.frombuffer(encode_jpeg(image, path), dtype=np.uint8)
        decoded = decode_jpeg(data, tf.reduction, path)
        if decoded.shape[:2] != tf.decoded_hw:
            raise UserError(f"camera image '{path}' is {image.shape[1]}x{image.shape[0]} but its sample_data says "
                            f"{tf.src_hw[1]}x{tf.src_hw[0]}; fix the tables or the image")
        return tf.apply(decoded)
