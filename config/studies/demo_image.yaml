# Imaging knobs on the default scene: migration grid spacing and number of shots migrated.
# The DEM and the seismic modelling run once per seed; only the image stage is swept.
name: demo_image
description: Reverse-time migration grid spacing and number of shots, against 1 m and 4 shots.
scene: ../config.yaml
seeds: [101, 102]
upto: image
reference:
  acquisition.shots: {first: 60.0, last: 180.0, count: 4}
  image.dx: 0.0        # the shots' grid (acquisition.dx = 1 m)
  image.shots: 0       # all 4
knobs:
  image_dx:
    settings:
      - {image.dx: 2.0}
      - {image.dx: 4.0}
  image_shots:
    settings:
      - {image.shots: 2}
      - {image.shots: 1}
