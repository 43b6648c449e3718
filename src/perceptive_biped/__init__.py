"""perceptive-biped: perceptive bipedal locomotion for Cassie in MuJoCo."""

__version__ = "0.1.0"
