add_library(tiltbench_plots STATIC src/svg.cpp src/sweep_plots.cpp src/record_plots.cpp)
target_include_directories(tiltbench_plots PUBLIC include)
target_link_libraries(tiltbench_plots PUBLIC tiltbench_estimators)
