# rosdep rules for the PyPI-only dependencies of the packages (ros/rosdistro's rosdep/python.yaml
# has no rule for them); the versions are those of requirements.lock. Register once:
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-wip.list
#   rosdep update
python3-clarabel-pip:
  debian:
    pip:
      packages: [clarabel]
  ubuntu:
    pip:
      packages: [clarabel]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
python3-mujoco-pip:
  debian:
    pip:
      packages: [mujoco]
  ubuntu:
    pip:
      packages: [mujoco]
python3-threadpoolctl-pip:
  debian:
    pip:
      packages: [threadpoolctl]
  ubuntu:
    pip:
      packages: [threadpoolctl]
