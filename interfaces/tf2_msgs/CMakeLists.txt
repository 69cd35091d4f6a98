# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
#
# tf2_msgs (ROS 2 Jazzy, geometry2 0.36) interface definitions, built only where the
# distribution lacks the package (the Makefile's tf2_msgs step). Field for field those of
# Jazzy's tf2_msgs, so the type hashes match; a real install's package takes its place.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The PyPI wheels' exported targets name the include folder of the interpreter they were built
# with (/opt/python/...), which does not exist here: drop include folders that do not exist from
# every imported target (the Python headers come from FindPython3 instead).
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(EXISTS "${_dir}" OR _dir MATCHES "^\\$<")
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
