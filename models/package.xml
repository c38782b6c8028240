<?xml version="1.0"?>
<package format="2">
  <name>coopft_drake</name>
  <version>0.1.0</version>
  <description>SDF models of the coopft_drake cooperative UARM II system (package://coopft_drake/sdf/...).</description>
  <maintainer email="coopft@example.org">coopft_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
