"""Applications: the ``tiltbot`` command line, the dm_control tasks and the Gymnasium adapter."""
