# The base everything may include: text formatting (strformat), a whole
# file as text with its reason (file_text), and the JSON
# object reader (every error with its JSON path), a worker thread that
# rests between rounds (worker.hpp). json_reader.hpp is
# header-only; who includes it links nlohmann-json.
add_library(tiltbench_core STATIC src/format.cpp src/file_text.cpp src/worker.cpp)
find_package(Threads REQUIRED)
target_link_libraries(tiltbench_core PUBLIC Threads::Threads)
target_include_directories(tiltbench_core PUBLIC include)
