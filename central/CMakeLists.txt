# tiltbench_central: the lab database on PostgreSQL (libpq). Issue 17: the
# connection today; replication from the stations' SQLite and the central
# queries build on it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PQ REQUIRED IMPORTED_TARGET libpq)
add_library(tiltbench_central STATIC src/pg.cpp)
target_include_directories(tiltbench_central PUBLIC include)
target_link_libraries(tiltbench_central PRIVATE PkgConfig::PQ)
