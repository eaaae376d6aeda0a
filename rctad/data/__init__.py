"""The nuScenes data layer: devkit tables -> `SampleRecord`s in the ego frame -> scene-ordered batches.

Entry points: `load_records(dataroot, version, split, data_cfg)` (build.py, cached by cache.py),
`SceneStreamLoader(records, dataroot, image_hw, batch_size, ...)` (loader.py: the batches of
docs/interfaces.md §1), `ScheduleCorruption(schedule, records)` (corrupt.py: the corruption hook),
`apply_record_faults(schedule, records)` (record_faults.py: lag / extrinsic, applied to the records),
`render_sample(record, dataroot, out_png)` (visualize.py). The torch parts are imported from their
modules, not here, so that `import rctad.data` stays light.
"""
from rctad.data.build import load_records
from rctad.data.records import Boxes, SampleRecord

__all__ = ["load_records", "SampleRecord", "Boxes"]
