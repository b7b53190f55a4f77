# libFuzzer targets (clang only): the CSV reader with the whole analysis, the
# station-config loader, and the REST request parsing. Configure a build of
# their own with clang and the sanitizers, e.g.
#   CXX=clang++-14 cmake -S . -B build-fuzz -G Ninja -DTILTBENCH_FUZZ=ON -DTILTBENCH_TESTS=OFF -DTILTBENCH_BENCH=OFF
#   cmake --build build-fuzz && build-fuzz/tests/fuzz/fuzz_csv -max_total_time=600 tests/fuzz/corpus/csv
# (.ci/fuzz does that for every target). Each target's committed seed corpus
# is tests/fuzz/corpus/<name>/.
foreach(target csv config requests)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_link_libraries(fuzz_${target} PRIVATE tiltbench_daemon)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
