# pt1300_dynamics as one ament_cmake package, so that a plain `colcon build` (and rosdep, bloom)
# sees everything the node needs: colcon stops descending into a directory once it is a package,
# so interfaces in a nested package were never built (docs/NODE.md, "Package layout").
#
#   - the interfaces of msg_defs/ (pt1300_dynamics/msg/..., pt1300_dynamics/srv/...)
#   - the Python package pt1300_dynamics (library, CLI, node) with ament_cmake_python
#   - the executables dynamics_node, sim_cell and pt1300 in lib/pt1300_dynamics (what `ros2 run` runs)
#   - config/, launch/, urdf/, rviz/ in share/pt1300_dynamics
#
# setup.py stays for a ROS-free `pip install .` of the library and the CLI.
cmake_minimum_required(VERSION 3.16)
project(pt1300_dynamics)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

file(GLOB _msgs RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "msg_defs/msg/*.msg")
file(GLOB _srvs RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "msg_defs/srv/*.srv")
# "<base>:<file>" keeps the interface names msg/X and srv/Y with the files under msg_defs/
set(_interfaces "")
foreach(_file IN LISTS _msgs _srvs)
  string(REGEX REPLACE "^msg_defs/" "" _rel "${_file}")
  list(APPEND _interfaces "${CMAKE_CURRENT_SOURCE_DIR}/msg_defs:${_rel}")
endforeach()
rosidl_generate_interfaces(${PROJECT_NAME}
  ${_interfaces}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs trajectory_msgs
)

# rosidl_generator_py installs the generated pt1300_dynamics/{msg,srv} (and an empty __init__.py)
# as the Python package of this name; the library's own modules join it there, after it. A
# module deleted from the source is removed from an earlier install first, so that nothing
# imports it from there (the generated msg/ and srv/ stay).
install(CODE "
  set(_dst \"\${CMAKE_INSTALL_PREFIX}/${PYTHON_INSTALL_DIR}/${PROJECT_NAME}\")
  file(GLOB_RECURSE _installed RELATIVE \"\${_dst}\" \"\${_dst}/*.py\")
  foreach(_f IN LISTS _installed)
    if(NOT _f MATCHES \"^(msg|srv)/\" AND
       NOT EXISTS \"${CMAKE_CURRENT_SOURCE_DIR}/${PROJECT_NAME}/\${_f}\")
      message(STATUS \"Removing (not in the source): \${_dst}/\${_f}\")
      file(REMOVE \"\${_dst}/\${_f}\")
    endif()
  endforeach()
")
install(DIRECTORY ${PROJECT_NAME}/ DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}"
  PATTERN "__pycache__" EXCLUDE PATTERN "*.pyc" EXCLUDE)
install(PROGRAMS scripts/dynamics_node scripts/sim_cell scripts/pt1300 DESTINATION lib/${PROJECT_NAME})
install(DIRECTORY config launch DESTINATION share/${PROJECT_NAME})
foreach(_dir urdf rviz)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${_dir}")
    install(DIRECTORY ${_dir} DESTINATION share/${PROJECT_NAME})
  endif()
endforeach()

if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  # The whole suite, as `make test` runs it; tests that need this repo's venv-only tools
  # (MuJoCo, Pinocchio, colcon, ...) skip with a reason where they are missing.
  ament_add_pytest_test(pt1300_dynamics_tests test TIMEOUT 3600
    WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}")
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
