cmake_minimum_required(VERSION 3.21)
project(nidm_msgs)

# The same file builds with `colcon build` on a full ROS 2 Jazzy install and with
# `pip install msg_defs` (scikit-build-core) against the ROS 2 wheels in a virtual environment.

find_package(Python3 REQUIRED COMPONENTS Interpreter)

# Wheels: the ament prefix is the environment the ROS wheels are installed in (the venv, or pip's
# isolated build environment), which nothing has put on AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH.
# On a sourced full install this finds the same prefix that is already on both paths.
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
    "import os, ament_index_python as a; print(os.path.realpath(os.path.join(os.path.dirname(a.__file__), '..', '..', '..', '..')))"
  OUTPUT_VARIABLE ROS_WHEEL_PREFIX
  OUTPUT_STRIP_TRAILING_WHITESPACE
  RESULT_VARIABLE _ament_index_found
  ERROR_QUIET)
if(_ament_index_found EQUAL 0 AND EXISTS "${ROS_WHEEL_PREFIX}/share/ament_index")
  if("$ENV{AMENT_PREFIX_PATH}" STREQUAL "")
    set(ENV{AMENT_PREFIX_PATH} "${ROS_WHEEL_PREFIX}")
  elseif(NOT "$ENV{AMENT_PREFIX_PATH}" MATCHES "(^|:)${ROS_WHEEL_PREFIX}(:|$)")
    set(ENV{AMENT_PREFIX_PATH} "$ENV{AMENT_PREFIX_PATH}:${ROS_WHEEL_PREFIX}")
  endif()
  list(APPEND CMAKE_PREFIX_PATH "${ROS_WHEEL_PREFIX}")
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleState.msg"
  "msg/TrafficScene.msg"
  "msg/ParameterSummary.msg"
  "msg/VehiclePrediction.msg"
  "msg/PredictionArray.msg"
  "msg/DriverTruth.msg"
  "msg/GroundTruth.msg"
  "msg/MergePlan.msg"
  DEPENDENCIES builtin_interfaces std_msgs)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# Wheels: the exported *__rosidl_generator_py targets of the message packages in the ROS wheels
# name include folders of the machine that built them (/opt/python/cp311-cp311/...), and a package
# built in pip's isolated environment names that temporary folder. Replace folders that do not
# exist by this interpreter's Python and NumPy include folders. A full install has none: no-op.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
get_directory_property(_imported_targets IMPORTED_TARGETS)
foreach(_target IN LISTS _imported_targets)
  get_target_property(_includes ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _includes)
    continue()
  endif()
  set(_kept "")
  set(_dropped FALSE)
  foreach(_dir IN LISTS _includes)
    if(_dir MATCHES "^/" AND NOT EXISTS "${_dir}")
      set(_dropped TRUE)
    else()
      list(APPEND _kept "${_dir}")
    endif()
  endforeach()
  if(_dropped)
    list(APPEND _kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    list(REMOVE_DUPLICATES _kept)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()
