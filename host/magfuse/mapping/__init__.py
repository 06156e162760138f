"""From driven samples to maps (docs/mapping.md): a robot drives, its node samples, the host makes a survey.

One module per job:
  drive      DriveSamples, the in-memory form of a drive (every RSSI and magnetometer sample with its pose)
  simdrive   a drive rendered by the world simulator along a magfuse.sim.trajectory path (a composition
             module: the one place of this package that imports the simulator)
  binning    samples -> cells: seed 003's square bins and seed 002's distance-mean filter (a CellMap), and
             the PointRecords of a new survey made of them
  densify    fingerprints predicted at cells never visited: IDW, GPR per column, log-distance path loss
  evaluate   the densification's evaluation: positioning error on fixes inside an undriven area
  frames     the 2D Helmert (similarity) transform between a robot's local frame and the site frame
  rank       permutation feature importance per anchor and magnetic input, and the k-best-anchor accuracy
  cli        the `magfuse map` verbs
"""
