# Passed as -DCMAKE_PROJECT_INCLUDE=<this file> (mk/ros.mk, the test fixture); CMake includes it
# after every project() call.
#
# Why: the PyPI ROS 2 Jazzy wheels' *__rosidl_generator_pyExport.cmake hard-code the wheel builder's
# /opt/python/cp311-cp311/include/python3.11 (and a NumPy include under it) in the imported
# targets' INTERFACE_INCLUDE_DIRECTORIES. CMake's generate step refuses non-existent include dirs
# of imported targets, so any package generating Python interfaces fails to configure.
#
# What: at the end of the top-level CMakeLists (cmake_language(DEFER), i.e. after every
# find_package), drop the include dirs that do not exist from every imported target of the top
# directory. Nothing installed is modified; the consuming targets still get the real Python and
# NumPy include dirs from their own find_package(Python3 ...). On a ROS host every entry exists
# and this is a no-op.
include_guard(GLOBAL)

function(_pt1300_drop_missing_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_dropped "")
    foreach(_dir IN LISTS _dirs)
      # Generator expressions cannot be checked here; keep them as they are.
      if(_dir MATCHES "\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        list(APPEND _dropped "${_dir}")
      endif()
    endforeach()
    if(_dropped)
      set_property(TARGET ${_target} PROPERTY INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
      message(STATUS "pt1300: ${_target}: dropped missing include dir(s) ${_dropped}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _pt1300_drop_missing_include_dirs)
