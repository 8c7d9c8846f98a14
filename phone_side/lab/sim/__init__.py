"""The hallway simulator: the paper's scenes in PyBullet, an expert driver, data collection.

Modules: `scenario` (scenario files, no PyBullet), `hallway_sim` (`HallwaySim`, `Outcome`),
`expert`, `oracle`, `collect`, `snapshot`, `gym_env`, and the world's parts (`world`, `camera`,
`car`, `motion`, `textures`).
"""
