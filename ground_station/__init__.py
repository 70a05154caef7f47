"""The ground station: real vehicles flown by the guardians (Motive's NatNet in, sticks out
through one Arduino per vehicle); `hil/` flies the same chain without hardware."""
