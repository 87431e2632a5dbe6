"""Robot models shipped with wlocomotion (one folder per robot: ``robot.xml`` + ``constants.py``)."""
