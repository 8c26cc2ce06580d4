"""The measurement chain and the motor drive between the simulated arm and every controller."""
