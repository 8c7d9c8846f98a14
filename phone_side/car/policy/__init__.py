"""The driving policy as the car runs it: a ViT with the paper's two heads (V, p), loaded from
a checkpoint and turned into steering and throttle for each camera frame.

Modules: `vit` (backbone), `model` (the heads), `checkpoint` (the file format), `inference`
(`DrivingPolicy`). Training lives in the lab (`phone_side.lab.training`).
"""
