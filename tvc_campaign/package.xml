<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tvc_campaign</name>
  <version>0.1.0</version>
  <description>Dispersion campaigns of tvc-hil (the tvc campaign verb): the controllers against plants drawn from a spec, on the compiled loop (numba), on local processes or a Dask cluster, with the results in Parquet and their figures. ROS-free.</description>
  <maintainer email="dev@tvc-hil.invalid">tvc-hil developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tvc_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the compiled loop, the result table, Dask, the progress bar, one BLAS thread per
       worker process -->
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <exec_depend>python3-dask-distributed-pip</exec_depend>
  <exec_depend>python3-tqdm-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
