"""Demonstration collection and conversion (ManiSkill .h5/.json, robosuite demo.hdf5): not implemented yet."""
