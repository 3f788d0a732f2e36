# The compiled whole-body tick, wip_wbc._kernel (docs/compiled_tick.md).  Built by setup.py's
# build_ext (pip install -e in the venv, colcon's ament_python), not by ament_cmake: the package
# stays ament_python.  Dependencies come from CMake configs: in the venv from
# site-packages/cmeel.prefix (pin, proxsuite, cmeel-eigen, cmeel-urdfdom-headers, cmeel-cereal)
# and pybind11's wheel; on a ROS 2 install from /opt/ros/<distro> (pinocchio, proxsuite,
# pybind11_vendor) and the system (Eigen).  setup.py puts the prefix of the Pinocchio that Python
# imports first, so the kernel links the libpinocchio the interpreter has loaded.
cmake_minimum_required(VERSION 3.16)
project(wip_wbc_kernel LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# The wheels' flags: -O3 -DNDEBUG and the baseline ISA.  No -march=native: Eigen's alignment
# (EIGEN_MAX_ALIGN_BYTES) follows the ISA and is part of libpinocchio's ABI.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(Python 3 COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)
# header-only: its base component (the SIMD variants want simde); configs without components
find_package(proxsuite CONFIG QUIET COMPONENTS proxsuite)
if(NOT proxsuite_FOUND)
  find_package(proxsuite CONFIG REQUIRED)
endif()

# three translation units that compile in parallel (Pinocchio's headers alone take ~1 min)
pybind11_add_module(_kernel NO_EXTRAS src/binding.cpp src/model.cpp src/controller.cpp)
target_link_libraries(_kernel PRIVATE pinocchio::pinocchio_default
                                      proxsuite::proxsuite Eigen3::Eigen)
set_target_properties(_kernel PROPERTIES CXX_VISIBILITY_PRESET hidden
                                         VISIBILITY_INLINES_HIDDEN ON
                                         INSTALL_RPATH_USE_LINK_PATH ON
                                         BUILD_WITH_INSTALL_RPATH OFF)
