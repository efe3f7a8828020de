// COMPILE CHECK ONLY, never shipped or run: the few UnityEngine signatures that Runtime/IartAssistBehaviour.cs
// and Samples~/BasicTask use, so that scripts/test_unity.sh can type-check them with mcs where no Unity is
// installed. Unity ignores folders ending in '~'. Behaviour is not simulated: every member throws.
using System;

namespace UnityEngine
{
    public class Object { }
    public class Component : Object
    {
        public Transform transform { get { throw new NotSupportedException(); } }
        public GameObject gameObject { get { throw new NotSupportedException(); } }
        public T GetComponent<T>() { throw new NotSupportedException(); }
    }
    public class Behaviour : Component { public bool enabled; }
    public class MonoBehaviour : Behaviour { }
    public class Transform : Component { public Vector3 position; public Vector3 localScale; }
    public class Renderer : Component { public Material material; }
    public class Material { public Color color; }
    public class LineRenderer : Renderer
    {
        public int positionCount; public float widthMultiplier; public bool useWorldSpace;
        public void SetPositions(Vector3[] p) { throw new NotSupportedException(); }
    }
    public class GameObject : Object
    {
        public string name;
        public Transform transform { get { throw new NotSupportedException(); } }
        public T AddComponent<T>() where T : Component { throw new NotSupportedException(); }
        public T GetComponent<T>() { throw new NotSupportedException(); }
        public static GameObject CreatePrimitive(PrimitiveType t) { throw new NotSupportedException(); }
    }
    public enum PrimitiveType { Sphere }
    public struct Vector3
    {
        public float x, y, z;
        public Vector3(float x, float y, float z) { this.x = x; this.y = y; this.z = z; }
        public static Vector3 one { get { return new Vector3(1, 1, 1); } }
        public static Vector3 operator *(Vector3 a, float d) { return new Vector3(a.x * d, a.y * d, a.z * d); }
    }
    public struct Color { public static Color green { get { return new Color(); } } public static Color white { get { return new Color(); } } }
    public struct Rect { public Rect(float x, float y, float w, float h) { } }
    public enum KeyCode { Space, UpArrow, DownArrow }
    public static class Input
    {
        public static bool GetKeyDown(KeyCode k) { throw new NotSupportedException(); }
        public static bool GetKey(KeyCode k) { throw new NotSupportedException(); }
    }
    public static class Time
    {
        public static float unscaledDeltaTime { get { throw new NotSupportedException(); } }
        public static double realtimeSinceStartupAsDouble { get { throw new NotSupportedException(); } }
    }
    public static class GUI { public static void Label(Rect r, string s) { throw new NotSupportedException(); } }
    public static class Debug
    {
        public static void Log(object m) { throw new NotSupportedException(); }
        public static void LogWarning(object m) { throw new NotSupportedException(); }
        public static void LogError(object m) { throw new NotSupportedException(); }
    }
    public static class Application
    {
        public static string productName { get { throw new NotSupportedException(); } }
        public static string streamingAssetsPath { get { throw new NotSupportedException(); } }
    }
    public class TextAsset : Object
    {
        public byte[] bytes { get { throw new NotSupportedException(); } }
        public string text { get { throw new NotSupportedException(); } }
    }
    [AttributeUsage(AttributeTargets.Field)] public class HeaderAttribute : Attribute { public HeaderAttribute(string h) { } }
    [AttributeUsage(AttributeTargets.Field)] public class TooltipAttribute : Attribute { public TooltipAttribute(string t) { } }
    [AttributeUsage(AttributeTargets.Class)] public class AddComponentMenu : Attribute { public AddComponentMenu(string m) { } }
    [AttributeUsage(AttributeTargets.Class, AllowMultiple = true)] public class RequireComponent : Attribute { public RequireComponent(Type t) { } }
}
