"""Flying without hardware: a fake Motive over a simulated plant, fake Arduinos on ptys, and
`runner`, which starts them with the ground station and the guardians (`mosquito hil`)."""
