# Injected with -DCMAKE_PROJECT_INCLUDE by tools/bootstrap.sh for the pip-installed ROS 2 wheels.
#
# The wheels' *__rosidl_generator_pyExport.cmake files list include directories of the machine
# that built them (/opt/python/...). CMake refuses imported targets with non-existent include
# paths at generate time. At the end of configure we drop exactly those entries; the package
# still finds this machine's Python and NumPy headers on its own. On a real ROS 2 install no
# entry matches and this file changes nothing.
function(_spsp_strip_build_host_includes)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^/opt/python/" AND NOT EXISTS "${_dir}")
        message(STATUS "spsp: dropping build-host include ${_dir} from ${_target}")
      else()
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _spsp_strip_build_host_includes)
