# tiltbench_central: the lab database on PostgreSQL (libpq): the connection,
# the central schema, the replicator that sends a station's outbox to it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PQ REQUIRED IMPORTED_TARGET libpq)

# The lab database's migrations, compiled in as db/ does the stations' ones.
include(${PROJECT_SOURCE_DIR}/cmake/embed_sql.cmake)
tiltbench_embed_sql(${CMAKE_CURRENT_BINARY_DIR}/central_migrations.cpp tiltbench::central kCentralMigrations kCentralMigrationCount
                    ${CMAKE_CURRENT_SOURCE_DIR}/migrations)

add_library(tiltbench_central STATIC src/pg.cpp src/central.cpp src/replicator.cpp src/lab.cpp src/lab_chain.cpp ${CMAKE_CURRENT_BINARY_DIR}/central_migrations.cpp)
target_include_directories(tiltbench_central PUBLIC include)
target_link_libraries(tiltbench_central PUBLIC tiltbench_db PRIVATE tiltbench_core PkgConfig::PQ)
