"""The nuScenes data layer: devkit tables -> `SampleRecord`s in the ego frame -> scene-ordered batches.

Entry points: `load_records(dataroot, version, split, data_cfg)` (build.py, cached by cache.py),
`SceneStreamLoader(records, dataroot, image_hw, batch_size, ...)` (loader.py: the batches of
docs/interfaces.md §1), `ScheduleCorruption(schedule, records)` (corrupt.py: the corruption hook),
`schedule_stream(schedule, records)` (corrupt.py: a schedule's record faults applied to the records,
its pixel faults as the hook), `apply_record_faults(schedule, records)` (record_faults.py: lag / extrinsic),
`render_sample(record, dataroot, out_png)` (visualize.py). The torch parts are imported from their
modules, not here, so that `import rctad.data` stays light.
"""
from rctad.data.build import load_records
from rctad.data.records import Boxes, SampleRecord

__all__ = ["load_records", "SampleRecord", "Boxes"]
