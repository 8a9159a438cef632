# Injected into every CMake package of the workspace with -DCMAKE_PROJECT_INCLUDE=<this file>
# (scripts/setup.sh). The ROS 2 PyPI wheels export imported targets whose
# INTERFACE_INCLUDE_DIRECTORIES hard-code the wheel builder's Python
# (/opt/python/cp311-cp311/...). CMake rejects a missing include directory, so any interface
# package depending on std_msgs fails to generate. At the end of configure we rewrite those paths
# to this venv's real Python and numpy include directories. No root needed, nothing outside the
# repository is touched, and it survives reinstalling the wheels. Needs CMake >= 3.21 (DEFER).
cmake_minimum_required(VERSION 3.21)

if(NOT DEFINED RBT_PYTHON_INCLUDE_DIR OR NOT DEFINED RBT_NUMPY_INCLUDE_DIR)
  message(FATAL_ERROR "fix_wheel_includes.cmake needs -DRBT_PYTHON_INCLUDE_DIR and -DRBT_NUMPY_INCLUDE_DIR")
endif()

function(rbt_fix_wheel_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_new "")
      set(_changed FALSE)
      foreach(_d IN LISTS _dirs)
        if(_d MATCHES "^/opt/python/cp311-cp311/include/python3")
          list(APPEND _new "${RBT_PYTHON_INCLUDE_DIR}")
          set(_changed TRUE)
        elseif(_d MATCHES "^/opt/python/cp311-cp311/.*numpy/_core/include")
          list(APPEND _new "${RBT_NUMPY_INCLUDE_DIR}")
          set(_changed TRUE)
        else()
          list(APPEND _new "${_d}")
        endif()
      endforeach()
      if(_changed)
        set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      endif()
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL rbt_fix_wheel_include_dirs)
