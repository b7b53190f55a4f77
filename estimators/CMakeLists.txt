add_library(tiltbench_estimators STATIC
  src/analytical_fit.cpp
  src/crb.cpp
  src/differential.cpp
  src/harmonic_fit.cpp
  src/model.cpp
  src/nonlinearity.cpp
  src/outliers.cpp
  src/reciprocal_differential.cpp
  src/reversal.cpp
  src/budget.cpp
  src/plan.cpp
  src/sine_fit.cpp
  src/scale.cpp
  src/stackup.cpp
  src/suite.cpp
  src/sweep.cpp
)
target_include_directories(tiltbench_estimators PUBLIC include)
# Eigen stays private: estimator headers include only the standard library.
target_link_libraries(tiltbench_estimators PUBLIC tiltbench_core PRIVATE Eigen3::Eigen)
