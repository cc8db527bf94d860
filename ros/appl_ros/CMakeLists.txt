cmake_minimum_required(VERSION 3.0.2)
project(appl_ros)
find_package(catkin REQUIRED)
catkin_package()
catkin_install_python(PROGRAMS scripts/appl_params scripts/appl_sim
  DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(DIRECTORY launch DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
