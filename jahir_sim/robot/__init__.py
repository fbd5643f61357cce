"""The JAHIR arm: kinematics (no MuJoCo) and motion generation."""
