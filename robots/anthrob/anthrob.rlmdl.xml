<?xml version="1.0" encoding="UTF-8"?>
<!-- The Anthrob arm, thesis Listing B.1 (RL rlmdl format), transcribed verbatim. -->
<rlmdl xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="rlmdl.xsd">
	<model>
		<manufacturer>Awtec</manufacturer>
		<name>AnthrobNoBiceps</name>
		<world id="frame0">
			<rotation><x>0</x><y>0</y><z>0</z></rotation>
			<translation><x>0</x><y>0</y><z>0</z></translation>
			<g><x>0</x><y>0</y><z>9.81</z></g>
		</world>
		<frame id="frameTurningPoint"/>
		<body id="upperArm">
			<cm><x>-0.0003</x><y>0.0025</y><z>-0.1257</z></cm>
			<i>
				<xx>2.53e-03</xx><yy>2.50e-03</yy><zz>6.45e-04</zz>
				<yz>2.56e-05</yz><xz>1.23e-06</xz><xy>2.45e-04</xy>
			</i>
			<m>0.704</m>
		</body>
		<frame id="frameElbowAxis"/>
		<frame id="foreArmPre"/>
		<body id="foreArm">
			<cm><x>0.0016</x><y>0.0012</y><z>-0.081</z></cm>
			<i>
				<xx>4.04e-04</xx><yy>4.0e-04</yy><zz>1.47e-05</zz>
				<yz>-2.82e-06</yz><xz>-1.01e-05</xz><xy>2.30e-07</xy>
			</i>
			<m>0.111</m>
		</body>
		<body id="endeffectorLoad">
			<cm><x>0</x><y>0</y><z>0</z></cm>
			<i>
				<xx>0</xx><yy>0</yy><zz>0</zz>
				<yz>0</yz><xz>0</xz><xy>0</xy>
			</i>
			<m>0</m>
		</body>
		<fixed id="linkBase">
			<frame><a idref="frame0"/><b idref="frameTurningPoint"/></frame>
			<rotation><x>0</x><y>0</y><z>0</z></rotation>
			<translation><x>0</x><y>-0.218</y><z>0.410</z></translation>
		</fixed>
		<spherical id="shoulder">
			<frame><a idref="frameTurningPoint"/><b idref="upperArm"/></frame>
		</spherical>
		<fixed id="linkUpper">
			<frame><a idref="upperArm"/><b idref="frameElbowAxis"/></frame>
			<rotation><x>90</x><y>0</y><z>0</z></rotation>
			<translation><x>0</x><y>0</y><z>-0.217</z></translation>
		</fixed>
		<revolute id="elbow">
			<frame><a idref="frameElbowAxis"/><b idref="foreArmPre"/></frame>
		</revolute>
		<fixed id="ElbowPre">
			<frame><a idref="foreArmPre"/><b idref="foreArm"/></frame>
			<rotation><x>-90</x><y>0</y><z>0</z></rotation>
			<translation><x>0</x><y>0</y><z>0</z></translation>
		</fixed>
		<fixed id="linkForeArm">
			<frame><a idref="foreArm"/><b idref="endeffectorLoad"/></frame>
			<rotation><x>0</x><y>0</y><z>0</z></rotation>
			<translation><x>0</x><y>0</y><z>-0.237</z></translation>
		</fixed>
	</model>
</rlmdl>
