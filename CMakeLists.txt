# The one wheel: scikit-build-core builds the native core (cpp/) and installs it beside the
# Python package (src/adaptarm, listed in pyproject.toml's wheel.packages), together with the
# shipped scenario and sweep files, which adaptarm.output.paths finds as package data.
cmake_minimum_required(VERSION 3.18)
project(adaptarm LANGUAGES CXX)

add_subdirectory(cpp)

if(SKBUILD)
  install(
    DIRECTORY scenarios sweeps
    DESTINATION adaptarm/output/data
    FILES_MATCHING PATTERN "*.toml" PATTERN "*.urdf")
endif()
