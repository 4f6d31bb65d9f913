cmake_minimum_required(VERSION 3.18)
project(imucore C)

# The C core: pure C99, no malloc, no globals, no I/O. See include/imucore/*.h.
option(IMU_BUILD_PYTHON "Build the CPython extension imulab._core" OFF)
option(IMU_BUILD_TESTS "Build the C unit tests (ctest)" ON)
option(IMU_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(IMU_PORTABLE "Leave out the x86-64 AVX2 and x87 paths (to test the portable ones)" OFF)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

set(IMU_WARNINGS -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Werror)
if(IMU_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

if(IMU_PORTABLE)
  add_compile_definitions(IMU_ALLAN_NO_AVX2 IMU_CSV_NO_X87 IMU_CSV_NO_SSE2)
endif()

file(GLOB IMU_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.c)
add_library(imucore STATIC ${IMU_SOURCES})
target_include_directories(imucore PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# No contraction of a * b + c into one fused multiply-add: every compiler and CPU (x86-64 with or
# without FMA, aarch64, a Cortex-M) rounds the same expressions the same way, so the AVX2 and
# portable Allan kernels give the same bits (the kernels fuse only where the bits are unchanged).
target_compile_options(imucore PRIVATE ${IMU_WARNINGS} -ffp-contract=off)
find_library(IMU_LIBM m)
if(IMU_LIBM)
  target_link_libraries(imucore PUBLIC ${IMU_LIBM})
endif()

if(IMU_BUILD_TESTS)
  enable_testing()
  file(GLOB IMU_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.c)
  foreach(test_src ${IMU_TESTS})
    get_filename_component(test_name ${test_src} NAME_WE)
    add_executable(${test_name} ${test_src})
    target_link_libraries(${test_name} PRIVATE imucore)
    target_compile_options(${test_name} PRIVATE ${IMU_WARNINGS} -ffp-contract=off)
    add_test(NAME ${test_name} COMMAND ${test_name})
  endforeach()
endif()

if(IMU_BUILD_PYTHON)
  find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
  file(GLOB IMU_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/*.c)
  Python_add_library(_core MODULE WITH_SOABI ${IMU_PY_SOURCES})
  target_link_libraries(_core PRIVATE imucore)
  target_compile_options(_core PRIVATE -Wall -Wextra -Werror)
  install(TARGETS _core DESTINATION imulab)
endif()
