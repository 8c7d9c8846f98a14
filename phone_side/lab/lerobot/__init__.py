"""Our route dataset to LeRobotDataset v3.0 and back (docs/dataset.md#lerobot-datasets).

One route is one episode, its label the episode's task, the expert's (steering, throttle) its
`action`, the camera its video. Only pyarrow and PyAV are needed, not the `lerobot` package,
which pins another torch: `export` and `importer` are the two directions, `layout` is what
they share.
"""
