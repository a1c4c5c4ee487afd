# planar-5r: calibrated parameters exported by pmcal (yaml); lengths in mm, angles in rad
# written by pmcal 0.1.0; plugin planar-5r (pmcal 0.1.0)
# date (UTC): 2026-12-15T05:40:27Z
# command: pmcal export planar-5r calibrated.json --format yaml --units mm -o calibrated.yaml
# input (parameters): calibrated.json sha256 9ea0cbd1cfb32c72b03a768448d73b30dab38838730503e4c29aba26478e773f
format: "pmcal-parameters"
version: 1
mechanism: "planar-5r"
units: "lengths in mm, angles in rad, gains 1"
legs:
  - leg: "1"
    parameters:
      - {name: "l", value: 750.8420893472871, unit: "mm", std: 0.717188891691441}
      - {name: "L", value: 1099.0150077507376, unit: "mm", std: 0.6798932470773443}
      - {name: "Ax", value: -498.4351920856156, unit: "mm", std: 0.6575242355784044}
      - {name: "Ay", value: 2.9764836784212516, unit: "mm", std: 0.8124953052987716}
      - {name: "k", value: 1.0039440296345274, unit: "1", std: 0.0011024902671903816}
      - {name: "gamma", value: 0.004693044280029901, unit: "rad", std: 0.0021775384731123415}
  - leg: "2"
    parameters:
      - {name: "l", value: 755.3335619525345, unit: "mm", std: 0.7025627963200907}
      - {name: "L", value: 1096.3700654697673, unit: "mm", std: 0.7003249498152032}
      - {name: "Ax", value: 496.56095651782454, unit: "mm", std: 0.7027635480038716}
      - {name: "Ay", value: 6.985373588424662, unit: "mm", std: 0.7912412132445796}
      - {name: "k", value: -0.9990609312157653, unit: "1", std: 0.0010477251674370594}
      - {name: "gamma", value: 3.1427145384479536, unit: "rad", std: 0.0020678916329365657}
