# Summary over the K samples of one estimated parameter, in that parameter's unit.

float32 mean   # sample mean [unit of the parameter]
float32 std    # sample standard deviation [unit of the parameter], >= 0
